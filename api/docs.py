"""The OpenAPI pages, Swagger UI at /docs and ReDoc at /redoc, from files the package ships.

FastAPI's stock pages load their scripts and styles from a CDN (and a favicon
from fastapi.tiangolo.com, fonts from Google), so on a ground station with no
internet /docs is a blank page. Here the same pages point at copies under
``api/static/vendor`` (versions and provenance in each folder's README),
served at ``/vendor``; nothing they load leaves the service. The pages, like
``/openapi.json``, need no token: they hold no fleet data, and Swagger UI's
"Authorize" button takes the token for the calls it makes.
"""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.openapi.docs import (
    get_redoc_html,
    get_swagger_ui_html,
    get_swagger_ui_oauth2_redirect_html,
)
from fastapi.staticfiles import StaticFiles

VENDOR_URL = "/vendor"
"""Where the vendored front-end files are served (``api/static/vendor`` in the package)."""

SWAGGER_UI_PARAMETERS = {
    # Swagger UI would send the schema to validator.swagger.io for its "valid" badge.
    "validatorUrl": None,
}


def install_docs(app: FastAPI) -> None:
    """Add /docs, its OAuth2 redirect page and /redoc to ``app``, and mount ``/vendor``.

    ``app`` is made with ``docs_url=None, redoc_url=None`` so FastAPI's CDN pages are
    not added as well.
    """
    title = app.title
    oauth2_redirect_url = app.swagger_ui_oauth2_redirect_url

    # Found through the installed package (importlib), not the working directory.
    app.mount(VENDOR_URL, StaticFiles(packages=[("api", "static/vendor")]), name="vendor")

    @app.get("/docs", include_in_schema=False)
    def swagger_ui(request: Request):
        root = _root_path(request)
        swagger = f"{root}{VENDOR_URL}/swagger-ui"
        return get_swagger_ui_html(
            openapi_url=f"{root}{app.openapi_url or ''}",
            title=f"{title} - Swagger UI",
            swagger_js_url=f"{swagger}/swagger-ui-bundle.js",
            swagger_css_url=f"{swagger}/swagger-ui.css",
            swagger_favicon_url=f"{swagger}/favicon-32x32.png",
            oauth2_redirect_url=oauth2_redirect_url and f"{root}{oauth2_redirect_url}",
            swagger_ui_parameters=SWAGGER_UI_PARAMETERS,
        )

    if oauth2_redirect_url:

        @app.get(oauth2_redirect_url, include_in_schema=False)
        def swagger_ui_redirect():
            return get_swagger_ui_oauth2_redirect_html()

    @app.get("/redoc", include_in_schema=False)
    def redoc(request: Request):
        root = _root_path(request)
        return get_redoc_html(
            openapi_url=f"{root}{app.openapi_url or ''}",
            title=f"{title} - ReDoc",
            redoc_js_url=f"{root}{VENDOR_URL}/redoc/redoc.standalone.js",
            redoc_favicon_url=f"{root}{VENDOR_URL}/swagger-ui/favicon-32x32.png",
            with_google_fonts=False,
        )


def _root_path(request: Request) -> str:
    """The prefix a reverse proxy serves the app under (empty when direct), as FastAPI uses."""
    return str(request.scope.get("root_path", "")).rstrip("/")
