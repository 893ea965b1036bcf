"""Every HTML page the service serves renders in headless Chromium with no network beyond loopback.

A field ground station is often offline; FastAPI's stock /docs loads Swagger UI
from a CDN and is a blank page there. The real app (a SwarmService whose one
MAVLink link reaches nothing) is served by uvicorn on a loopback port and every
page found in its routes is loaded with every non-loopback request refused
(tests/browser.py): each must show its real content, log no error and ask for
nothing offsite. Pages are found from ``app.routes``, so one added later (the
console at /) is covered without editing this file; a page with content worth
naming gets an entry in :data:`CHECKS`.
"""

from __future__ import annotations

import threading
import tomllib
from collections.abc import Callable, Iterator
from fnmatch import fnmatch
from importlib import resources
from pathlib import Path

import httpx
import pytest
from browser import chromium, chromium_or_skip
from fastapi import FastAPI
from fastapi.responses import HTMLResponse
from fastapi.routing import APIRoute
from helpers import REPO, free_tcp_port, tcp_endpoint, wait_until
from starlette.routing import Route

pytestmark = pytest.mark.e2e  # uvicorn, Zenoh and a browser on loopback sockets

TOKEN = "t0ken-for-the-offline-pages-0123"

VENDORED = (
    "static/vendor/swagger-ui/swagger-ui-bundle.js",
    "static/vendor/swagger-ui/swagger-ui.css",
    "static/vendor/swagger-ui/favicon-32x32.png",
    "static/vendor/swagger-ui/LICENSE",
    "static/vendor/swagger-ui/NOTICE",
    "static/vendor/swagger-ui/README.md",
    "static/vendor/redoc/redoc.standalone.js",
    "static/vendor/redoc/LICENSE",
    "static/vendor/redoc/README.md",
)
"""What /docs and /redoc load, with the licences that must travel with it (paths in ``api``)."""


class Served:
    """The app and where uvicorn serves it."""

    def __init__(self, app: FastAPI, base_url: str) -> None:
        self.app = app
        self.base_url = base_url


@pytest.fixture(scope="module")
def served(tmp_path_factory) -> Iterator[Served]:
    """The real app over a real SwarmService, on uvicorn in a thread on a free loopback port."""
    import uvicorn

    from api.app import create_app
    from api.settings import Settings
    from gcs.history import MissionHistory
    from gcs.service import SwarmService

    chromium_or_skip()  # no stack to start when there is no browser to drive
    data = tmp_path_factory.mktemp("offline")
    service = SwarmService(
        ["udpout:127.0.0.1:9"],  # the discard port: no vehicle, nothing leaves loopback
        history=MissionHistory(data / "missions.sqlite3"),
        runs_dir=data,
        zenoh_listen=[tcp_endpoint()],
    )
    app = create_app(service, Settings(token=TOKEN, data_dir=data))
    port = free_tcp_port()
    server = uvicorn.Server(
        uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on")
    )
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    try:
        wait_until(lambda: server.started or not thread.is_alive(), 30, "uvicorn to start")
        assert server.started, "uvicorn stopped before serving (its log is above)"
        yield Served(app, f"http://127.0.0.1:{port}")
    finally:
        server.should_exit = True
        thread.join(timeout=30)
        assert not thread.is_alive(), "uvicorn did not shut down within 30 s"


def html_pages(app: FastAPI, base_url: str) -> list[str]:
    """The paths of the GET routes that answer with an HTML page a person opens.

    Candidates: GET routes without path parameters that are left out of the
    OpenAPI schema or declare an HTML response. Each is asked for (headers only,
    so a stream cannot hold the test) and kept when it answers 200 text/html.
    Swagger UI's OAuth2 redirect is HTML too, but only a popup opened by /docs
    can run it.
    """
    skip = {app.swagger_ui_oauth2_redirect_url}
    candidates = []
    for route in app.routes:
        if not isinstance(route, Route) or "GET" not in (route.methods or ()):
            continue
        if "{" in route.path or route.path in skip:
            continue
        if isinstance(route, APIRoute):
            # A DefaultPlaceholder when the route names none: the app's JSON default.
            kind = getattr(route.response_class, "value", route.response_class)
            html = isinstance(kind, type) and issubclass(kind, HTMLResponse)
        else:
            html = False
        if html or not getattr(route, "include_in_schema", True):
            candidates.append(route.path)
    pages = []
    with httpx.Client(base_url=base_url, timeout=10.0) as client:
        for path in candidates:
            with client.stream("GET", path) as response:
                kind = response.headers.get("content-type", "")
                if response.status_code == 200 and kind.startswith("text/html"):
                    pages.append(path)
    return pages


def operations(app: FastAPI) -> list[tuple[str, str, dict]]:
    """(method, path, operation) for every operation in the app's OpenAPI schema."""
    return [
        (method, path, op)
        for path, item in app.openapi()["paths"].items()
        for method, op in item.items()
    ]


def check_swagger_ui(page, app: FastAPI) -> None:
    """The operations are drawn, one block each, with their paths; the API's title shows."""
    ops = operations(app)
    page.wait_for_selector(".opblock", timeout=20_000)
    assert page.locator(".opblock").count() == len(ops)
    assert page.locator(".information-container .title").inner_text().startswith(app.title)
    text = page.locator("#swagger-ui").inner_text()
    for _, path, _ in ops:
        assert path in text, f"Swagger UI does not show {path}"
    assert "/missions" in text


def check_redoc(page, app: FastAPI) -> None:
    """The API's title heads the page and every operation has its section and menu entry."""
    ops = operations(app)
    page.wait_for_selector("h1", timeout=20_000)
    assert page.locator("h1").first.inner_text().startswith(app.title)
    for _, _, op in ops:
        section = page.locator(f'[data-section-id="operation/{op["operationId"]}"]')
        assert section.count() == 1, f"ReDoc has no section for {op['operationId']}"
    menu = page.locator('[role="menuitem"]').all_inner_texts()
    assert any(ops[0][2]["summary"] in item for item in menu), menu


CHECKS: dict[str, Callable] = {"/docs": check_swagger_ui, "/redoc": check_redoc}
"""Each known page's proof that it drew its real content (the others: visible text)."""


def test_every_page_renders_offline(served: Served, tmp_path: Path) -> None:
    pages = html_pages(served.app, served.base_url)
    assert {"/docs", "/redoc"} <= set(pages), pages
    redirect_path = served.app.swagger_ui_oauth2_redirect_url
    assert redirect_path is not None
    redirect = httpx.get(served.base_url + redirect_path, timeout=10)
    assert redirect.status_code == 200, "Swagger UI's OAuth2 redirect page is not served"
    with chromium(viewport={"width": 1280, "height": 900}) as context:
        for path in pages:
            page = context.new_page()
            errors: list[str] = []
            page.on("console", lambda m, e=errors: m.type == "error" and e.append(m.text))
            page.on("pageerror", lambda exc, e=errors: e.append(f"uncaught: {exc}"))
            page.on(
                "response",
                lambda r, e=errors: r.status >= 400 and e.append(f"{r.status} {r.url}"),
            )
            response = page.goto(served.base_url + path, wait_until="load")
            assert response is not None, path
            assert response.ok, (path, response.status)
            CHECKS.get(path, check_visible_text)(page, served.app)
            page.wait_for_load_state("networkidle")  # late requests (images, workers) too
            name = path.strip("/").replace("/", "_") or "root"
            page.screenshot(path=tmp_path / f"{name}.png")
            assert page.title(), f"{path} has no title"
            assert not context.offsite, f"{path} asked beyond loopback: {context.offsite}"
            assert not errors, f"{path}: {errors}"
            page.close()


def check_visible_text(page, _app: FastAPI) -> None:
    """A page without a named check must at least draw some text."""
    page.wait_for_function("document.body && document.body.innerText.trim().length > 0")


def test_vendored_files_ship_with_the_package() -> None:
    """The installed package finds the files, and its package data (the wheel's) holds them."""
    api = resources.files("api")
    for name in VENDORED:
        assert api.joinpath(name).is_file(), f"api/{name} missing"
    patterns = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"
    ]["api"]
    root = REPO / "api"
    vendored = [p for p in (root / "static" / "vendor").rglob("*") if p.is_file()]
    assert vendored
    for p in vendored:
        rel = p.relative_to(root).as_posix()
        assert any(fnmatch(rel, pattern) for pattern in patterns), f"{rel} not in package-data"
    assert not [p for p in vendored if p.suffix == ".map"], "source maps are not shipped"
