"""Every HTML page the service serves renders in headless Chromium with no network beyond loopback.

A field ground station is often offline; FastAPI's stock /docs loads Swagger UI
from a CDN and is a blank page there. The real app (a SwarmService whose one
MAVLink link reaches nothing) is served by uvicorn on a loopback port and every
page found in its routes is loaded with every non-loopback request refused
(tests/browser.py): each must show its real content, log no error and ask for
nothing offsite. Pages are found from ``app.routes``, so one added later (the
console at /) is covered without editing this file; a page with content worth
naming gets an entry in :data:`CHECKS`. The docs site (mkdocs) is held to the
same rule, its mermaid diagrams included. Screenshots go to each test's tmp_path.
"""

from __future__ import annotations

import functools
import os
import re
import subprocess
import sys
import threading
import time
import tomllib
from collections.abc import Callable, Iterator
from fnmatch import fnmatch
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from importlib.util import find_spec
from pathlib import Path
from urllib.parse import urlsplit

import httpx
import pytest
from browser import chromium, chromium_or_skip, is_loopback_url
from fastapi import FastAPI
from fastapi.responses import HTMLResponse
from fastapi.routing import APIRoute
from helpers import REPO, free_tcp_port, tcp_endpoint, wait_until
from starlette.routing import Route

pytestmark = pytest.mark.e2e  # uvicorn, Zenoh and a browser on loopback sockets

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
    # No token (allowed on loopback): every page gets all it asks for, so everything it would
    # load with the operator's token is loaded here too. The token flow is the console's test.
    app = create_app(service, Settings(token=None, data_dir=data))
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


class Watch:
    """What one page does: its errors as they come, and whether its traffic has settled.

    Errors are console errors, uncaught exceptions and answers of 400 and up. A request
    counts as done once its answer's headers are in (or it failed), so a page that holds
    a live stream open (the console) still settles, which Playwright's "networkidle" never
    does for it.
    """

    QUIET_S = 0.5
    """How long no request may start or end before the page counts as settled."""

    def __init__(self, page) -> None:
        self.page = page
        self.errors: list[str] = []
        self.pending: set = set()
        self.last_s = time.monotonic()
        page.on("console", self._console)
        page.on("pageerror", lambda exc: self.errors.append(f"uncaught: {exc}"))
        page.on("request", self._started)
        page.on("response", self._answered)
        page.on("requestfailed", self._ended)

    def _console(self, message) -> None:
        if message.type == "error":
            self.errors.append(message.text)

    def _started(self, request) -> None:
        self.pending.add(request)
        self.last_s = time.monotonic()

    def _answered(self, response) -> None:
        if response.status >= 400:
            self.errors.append(f"{response.status} {response.url}")
        self._ended(response.request)

    def _ended(self, request) -> None:
        self.pending.discard(request)
        self.last_s = time.monotonic()

    def settle(self, timeout_s: float = 20.0) -> None:
        """Wait until nothing has been asked for QUIET_S: late loads (images, workers) too."""
        wait_until(
            lambda: not self.pending and time.monotonic() - self.last_s >= self.QUIET_S,
            timeout_s,
            f"{self.page.url} to stop loading (pending: {[r.url for r in self.pending]})",
            step_s=0,
            poke=lambda: self.page.wait_for_timeout(50),  # the sync API hears events only here
        )


def check_visible_text(page, _app: FastAPI) -> None:
    """A page without a named check must at least draw some text."""
    page.wait_for_function("document.body && document.body.innerText.trim().length > 0")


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
            watch = Watch(page)
            response = page.goto(served.base_url + path, wait_until="load")
            assert response is not None, path
            assert response.ok, (path, response.status)
            CHECKS.get(path, check_visible_text)(page, served.app)
            watch.settle()
            name = path.strip("/").replace("/", "_") or "root"
            page.screenshot(path=tmp_path / f"{name}.png")
            assert page.title(), f"{path} has no title"
            assert not context.offsite, f"{path} asked beyond loopback: {context.offsite}"
            assert not watch.errors, f"{path}: {watch.errors}"
            page.close()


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


class _QuietFiles(SimpleHTTPRequestHandler):
    def log_message(self, format, *args) -> None:
        pass


@pytest.mark.timeout(300)  # a dozen pages that each parse mermaid.js (3.6 MB): slow under load
def test_docs_site_renders_offline(tmp_path: Path) -> None:
    """The built docs site: no page names anything beyond loopback to load, and the pages
    that do more than show text (the home page, every page with a diagram) load from loopback
    alone in the browser, their mermaid diagrams drawn. (The pages are one template: the
    browser's time goes where a page can fetch more than its HTML says.)

    mkdocs-material fetches mermaid.js from unpkg.com unless the page already has it;
    the site ships it (docs/javascripts/mermaid). A diagram is drawn when the theme has
    replaced its ``pre.mermaid`` source with a ``div.mermaid`` holding the SVG (in a
    closed shadow root, so its height is what a test can see).
    """
    chromium_or_skip()
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    if find_spec("mkdocs") is None or find_spec("material") is None:
        pytest.skip("docs site: mkdocs-material is not installed (the dev extra)")
    site = tmp_path / "site"
    # Not strict: a broken link is make lint's finding; this test is about what pages fetch.
    subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--no-strict", "-q", "--site-dir", str(site)],
        cwd=REPO,
        env=dict(os.environ, NO_MKDOCS_2_WARNING="1"),
        check=True,
        timeout=120,
    )
    diagrams = {
        page.name: len(re.findall(r'<pre class="mermaid"', page.read_text()))
        for page in sorted(site.glob("*.html"))
    }
    assert diagrams.get("architecture.html", 0) >= 2, diagrams
    for page in sorted(site.glob("*.html")):
        loads = re.findall(r'<(?:script|img|iframe)[^>]*\ssrc="([^"]+)"', page.read_text())
        loads += re.findall(r'<link[^>]*\shref="([^"]+)"', page.read_text())
        offsite = [
            u
            for u in loads
            if urlsplit(u).scheme in ("http", "https", "")
            and urlsplit(u).netloc
            and not is_loopback_url(u)
        ]
        assert not offsite, f"{page.name} loads from beyond loopback: {offsite}"
    rendered = {n: c for n, c in diagrams.items() if c or n == "index.html"}
    handler = functools.partial(_QuietFiles, directory=str(site))
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, name="docs-site", daemon=True)
    thread.start()
    base_url = f"http://127.0.0.1:{server.server_address[1]}"
    try:
        with chromium(viewport={"width": 1280, "height": 900}) as context:
            for name, count in rendered.items():
                page = context.new_page()
                watch = Watch(page)
                page.goto(f"{base_url}/{name}", wait_until="load")
                if count:
                    try:
                        page.wait_for_function(
                            "n => !document.querySelector('pre.mermaid')"
                            " && document.querySelectorAll('div.mermaid').length === n",
                            arg=count,
                            timeout=20_000,
                        )
                    except PlaywrightTimeout:
                        raise AssertionError(
                            f"{name}: {count} diagrams not drawn in 20 s; asked beyond"
                            f" loopback: {context.offsite}; errors: {watch.errors}"
                        ) from None
                    heights = page.eval_on_selector_all(
                        "div.mermaid", "els => els.map(e => e.getBoundingClientRect().height)"
                    )
                    assert all(h > 50 for h in heights), (name, heights)
                    page.screenshot(path=tmp_path / name.replace(".html", ".png"), full_page=True)
                watch.settle()
                assert not context.offsite, f"{name} asked beyond loopback: {context.offsite}"
                assert not watch.errors, f"{name}: {watch.errors}"
                page.close()
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=10)
