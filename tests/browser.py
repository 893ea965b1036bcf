"""Headless Chromium for the browser tests, cut off from every network but loopback.

Debian's ``chromium`` (``/usr/bin/chromium``) driven by Playwright; Playwright's
own browser download is not used (it fails on a closed network). ``make test``
installs the package where it can (root on Debian); where it could not,
:func:`chromium_or_skip` skips the browser tests only, saying why in one line.

Every page gets a route guard: a request to anything but loopback is aborted
and kept in ``page.offsite``, so a test can assert that the page needed no
network (the field ground station is offline).
"""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Iterator
from urllib.parse import urlsplit

import pytest

CHROMIUM = os.environ.get("SWARM_CHROMIUM", "/usr/bin/chromium")
LAUNCH_ARGS = [
    "--no-sandbox",  # CI runs as root
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",  # else Chromium dials Google at start
    "--disable-component-update",
    "--disable-sync",
]
LOOPBACK_HOSTS = {"127.0.0.1", "localhost", "::1", "[::1]"}


def chromium_or_skip() -> str:
    """The Chromium binary, or skip the calling test naming what is missing."""
    path = CHROMIUM if os.path.isfile(CHROMIUM) else shutil.which("chromium")
    if not path:
        pytest.skip(f"browser test: no Chromium at {CHROMIUM} (make test installs it as root)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        pytest.skip("browser test: the playwright package is not installed")
    return path


def is_loopback_url(url: str) -> bool:
    parts = urlsplit(url)
    if parts.scheme in ("data", "blob", "about"):
        return True
    host = parts.hostname or ""
    return host in LOOPBACK_HOSTS or host.startswith("127.")


@contextlib.contextmanager
def chromium(**context_options) -> Iterator:
    """A Playwright browser context on Debian's Chromium, loopback only, closed on exit.

    Pages made from it carry ``page.offsite``: the non-loopback URLs they tried.
    """
    from playwright.sync_api import sync_playwright

    path = chromium_or_skip()
    with sync_playwright() as pw:
        # Playwright gives the browser a fresh temporary profile and removes it on close.
        browser = pw.chromium.launch(executable_path=path, headless=True, args=LAUNCH_ARGS)
        try:
            context = browser.new_context(**context_options)
            offsite: list[str] = []

            def guard(route) -> None:
                if is_loopback_url(route.request.url):
                    route.continue_()
                else:
                    offsite.append(route.request.url)
                    route.abort("internetdisconnected")

            context.route("**/*", guard)
            context.offsite = offsite
            yield context
        finally:
            browser.close()
