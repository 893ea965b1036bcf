"""The OpenAPI pages: Swagger UI at /docs, ReDoc at /redoc.

Seam of issue 16, still FastAPI's stock pages (their scripts come from a CDN);
serving them from files the package ships replaces this.
"""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html


def install_docs(app: FastAPI) -> None:
    """Add /docs and /redoc to ``app`` (made with ``docs_url=None, redoc_url=None``)."""
    title = app.title

    @app.get("/docs", include_in_schema=False)
    def swagger_ui():
        return get_swagger_ui_html(openapi_url=app.openapi_url or "", title=f"{title} - Swagger UI")

    @app.get("/redoc", include_in_schema=False)
    def redoc():
        return get_redoc_html(openapi_url=app.openapi_url or "", title=f"{title} - ReDoc")
