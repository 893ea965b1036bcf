"""What a client may cost the web side, enforced before the app touches the request.

The flight control loop runs in a thread of this same process: every byte the
API reads and every JSON document it parses is time taken from the loop (the
GIL). A FastAPI dependency runs only after the body has been read and parsed
into its pydantic model, so checks there come too late. :class:`Guard` is a
pure ASGI layer (BaseHTTPMiddleware would buffer the body first) in front of
the app that, in this order:

1. checks the bearer token of every route that needs it (the routes that
   depend on the app's token check; /healthz and the pages stay public), and
   answers 401 before a byte of the body is read;
2. answers 413 at once to a ``Content-Length`` over ``max_body_bytes``, and
   counts a body without one as it comes, refusing it once past the limit;
3. holds a slot for each long-lived stream (/telemetry, /console/live), at
   most ``max_streams_per_client`` per client address (429) and
   ``max_streams`` in all (503 with ``Retry-After``), released when the
   stream ends or its client goes away.

A refusal with a body still to come closes the connection, so the server
does not go on reading (and discarding) what the client sends.
"""

from __future__ import annotations

import secrets
import threading
from collections.abc import Callable, Iterable
from typing import Any

from fastapi.dependencies.models import Dependant
from starlette.datastructures import Headers
from starlette.exceptions import HTTPException
from starlette.responses import JSONResponse
from starlette.routing import BaseRoute, Match
from starlette.types import ASGIApp, Message, Receive, Scope, Send

DENIED = "a valid bearer token is required"
"""The 401's detail, the same from this layer and from the route's dependency."""
RETRY_AFTER_S = 5
"""Retry-After of a stream refused for the total cap, s."""


class BodyTooLarge(HTTPException):
    """A request body past the limit; an HTTPException so FastAPI answers it as raised (413)."""

    def __init__(self, limit_bytes: int) -> None:
        super().__init__(413, too_large(limit_bytes), headers={"Connection": "close"})


def too_large(limit_bytes: int) -> str:
    return (
        f"the request body is over the limit of {limit_bytes} bytes "
        f"({limit_bytes / 2**20:.1f} MiB, the API's max_body_bytes)"
    )


# ------------------------------------------------------------------ the token


def bearer_credentials(authorization: str | None) -> str | None:
    """The token of an ``Authorization: Bearer <token>`` header, as FastAPI's HTTPBearer
    reads it (scheme in any case, the token stripped); None for anything else."""
    if not authorization:
        return None
    scheme, _, token = authorization.partition(" ")
    token = token.strip()
    if not scheme or not token or scheme.lower() != "bearer":
        return None
    return token


def token_matches(given: str | None, token: str) -> bool:
    """Constant-time comparison, so the answer's timing does not leak the token."""
    return given is not None and secrets.compare_digest(given.encode(), token.encode())


def protected_routes(routes: Callable[[], Iterable[BaseRoute]], check: Callable[..., Any]):
    """A predicate ``protected(scope)``: whether the route the router would pick for
    ``scope`` depends on ``check`` (the app's token dependency).

    The router's own matching, in its order: the first full match decides, as it
    does for the request; no full match (a 404, a 405) is not protected, as today.
    ``routes`` is read at each call, so routes added after the guard are seen.
    """
    flags: dict[int, bool] = {}

    def depends(dependant: Dependant) -> bool:
        return any(d.call is check or depends(d) for d in dependant.dependencies)

    def protected(scope: Scope) -> bool:
        for route in routes():
            match, _ = route.matches(scope)
            if match is Match.FULL:
                key = id(route)
                if key not in flags:
                    dependant = getattr(route, "dependant", None)
                    flags[key] = dependant is not None and depends(dependant)
                return flags[key]
        return False

    return protected


# ------------------------------------------------------------------ the streams


class StreamSlots:
    """Open streams by client address, within a cap per client and a cap in all.

    Taken and given back on the server's event loop; a lock all the same, since
    a test client may run apps on threads of its own.
    """

    def __init__(self, *, per_client: int, total: int) -> None:
        self.per_client = per_client
        self.total = total
        self._open: dict[str, int] = {}
        self._lock = threading.Lock()

    def open(self, client: str | None = None) -> int:
        """Streams open now, of ``client`` or in all."""
        with self._lock:
            return sum(self._open.values()) if client is None else self._open.get(client, 0)

    def acquire(self, client: str) -> tuple[int, str, dict[str, str]] | None:
        """Take a slot for ``client``; or, refused, (status, detail, headers)."""
        with self._lock:
            if self._open.get(client, 0) >= self.per_client:
                return (
                    429,
                    f"at most {self.per_client} streams may be open per client "
                    "(the API's max_streams_per_client): close one first",
                    {"Retry-After": str(RETRY_AFTER_S)},
                )
            if sum(self._open.values()) >= self.total:
                return (
                    503,
                    f"the API serves at most {self.total} streams at once "
                    "(its max_streams): try again later",
                    {"Retry-After": str(RETRY_AFTER_S)},
                )
            self._open[client] = self._open.get(client, 0) + 1
            return None

    def release(self, client: str) -> None:
        with self._lock:
            left = self._open.get(client, 0) - 1
            if left > 0:
                self._open[client] = left
            else:
                self._open.pop(client, None)


# ------------------------------------------------------------------ the layer


class Guard:
    """The pure ASGI layer of this module's docstring, in front of the app."""

    def __init__(
        self,
        app: ASGIApp,
        *,
        token: str | None,
        max_body_bytes: int,
        protected: Callable[[Scope], bool],
        stream_paths: frozenset[str],
        slots: StreamSlots,
    ) -> None:
        self.app = app
        self.token = token
        self.max_body_bytes = max_body_bytes
        self.protected = protected
        self.stream_paths = stream_paths
        self.slots = slots

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        if self.token is not None and self.protected(scope):
            given = bearer_credentials(headers.get("authorization"))
            if not token_matches(given, self.token):
                await _answer(
                    scope,
                    receive,
                    send,
                    401,
                    DENIED,
                    {"WWW-Authenticate": "Bearer"},
                    close=_has_body(headers),
                )
                return
        length = _content_length(headers)
        if length is not None and length > self.max_body_bytes:
            await _answer(scope, receive, send, 413, too_large(self.max_body_bytes), close=True)
            return
        if _route_path(scope) not in self.stream_paths:
            await self._counted(scope, receive, send)
            return
        client = scope.get("client")
        address = str(client[0]) if client else "unknown"
        refused = self.slots.acquire(address)
        if refused is not None:
            status, detail, extra = refused
            await _answer(scope, receive, send, status, detail, extra, close=_has_body(headers))
            return
        try:
            await self._counted(scope, receive, send)
        finally:
            self.slots.release(address)

    async def _counted(self, scope: Scope, receive: Receive, send: Send) -> None:
        """The app, with the body counted as the app reads it."""
        limit = self.max_body_bytes
        received = 0
        started = False

        async def counted_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    raise BodyTooLarge(limit)
            return message

        async def watched_send(message: Message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, counted_receive, watched_send)
        except BodyTooLarge:
            # FastAPI answers it from a route; read elsewhere (a stream's disconnect watch) it
            # comes here, answered if nothing was sent yet.
            if started:
                raise
            await _answer(scope, receive, send, 413, too_large(limit), close=True)


async def _answer(
    scope: Scope,
    receive: Receive,
    send: Send,
    status: int,
    detail: str,
    headers: dict[str, str] | None = None,
    *,
    close: bool,
) -> None:
    """A JSON ``{"detail": ...}`` answer, as the app's own errors are; ``close`` ends the
    connection after it (uvicorn then stops reading the body the client is still sending)."""
    headers = dict(headers or {})
    if close:
        headers["Connection"] = "close"
    await JSONResponse({"detail": detail}, status_code=status, headers=headers)(
        scope, receive, send
    )


def _content_length(headers: Headers) -> int | None:
    try:
        return int(headers["content-length"])
    except (KeyError, ValueError):
        return None


def _has_body(headers: Headers) -> bool:
    """Whether the client may still be sending a body (then a refusal closes the connection)."""
    return "transfer-encoding" in headers or (_content_length(headers) or 0) > 0


def _route_path(scope: Scope) -> str:
    """The path as the routes see it (without a reverse proxy's root_path)."""
    path = str(scope["path"])
    root = str(scope.get("root_path", ""))
    return path[len(root) :] if root and path.startswith(root) else path
