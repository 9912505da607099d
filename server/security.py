"""Limits and access: a request-body size cap, a last-resort error answer and the same-origin rule (ASGI
middleware), and a bearer token for mutating routes."""

from __future__ import annotations

import hmac
import ipaddress
import json
import logging
from urllib.parse import urlsplit

from fastapi import HTTPException, Request
from starlette.exceptions import HTTPException as StarletteHTTPException

from .bounds import DEFAULT_MAX_BODY_BYTES

log = logging.getLogger("dfsph.app")

__all__ = ["DEFAULT_MAX_BODY_BYTES", "BodySizeLimit", "LastResort", "LoopbackHostOnly", "SameOriginOnly", "token_checker"]


def is_loopback(host: str) -> bool:
    if host in ("localhost", ""):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


async def send_json(send, status: int, detail: str, headers: tuple = ()) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()), *headers]})
    await send({"type": "http.response.body", "body": body})


class _TrackedSend:
    """An ASGI `send` that remembers whether the response has started (after that, no error answer can be sent)."""

    def __init__(self, send):
        self.send, self.started = send, False

    async def __call__(self, message):
        if message["type"] == "http.response.start":
            self.started = True
        await self.send(message)


class LastResort:
    """A bug in a route answers 500 with a one-line detail instead of reaching the ASGI server, which would also
    close the client's keep-alive connection. Bad input never gets here: the routes' validation answers 4xx."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        tracked = _TrackedSend(send)
        try:
            await self.app(scope, receive, tracked)
        except StarletteHTTPException:
            raise  # BodySizeLimit's 413, raised inside the body read, is answered further out
        except Exception as e:
            log.exception("%s %s failed", scope.get("method"), scope.get("path"))
            if tracked.started:
                raise
            await send_json(send, 500, f"internal error: {type(e).__name__} (see the server log)")


class BodySizeLimit:
    """Answer 413 to a body larger than `max_bytes`, whether it says its length up front or streams."""

    def __init__(self, app, max_bytes: int = DEFAULT_MAX_BODY_BYTES):
        self.app = app
        self.max_bytes = max_bytes

    async def _reject(self, send):
        await send_json(send, 413, f"request body larger than {self.max_bytes} bytes")

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        for name, value in scope.get("headers", []):
            if name == b"content-length":
                try:
                    too_big = int(value) > self.max_bytes
                except ValueError:
                    too_big = False
                if too_big:
                    return await self._reject(send)
        seen = 0

        async def counted_receive():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:
                    # raised inside the route's body read: FastAPI's exception handling turns it into the 413
                    raise HTTPException(413, f"request body larger than {self.max_bytes} bytes")
            return message

        tracked = _TrackedSend(send)
        try:
            await self.app(scope, counted_receive, tracked)
        except HTTPException:
            if not tracked.started:
                await self._reject(send)


SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
DEFAULT_PORTS = {"http": 80, "https": 443}


def _host_port(netloc: str, scheme: str) -> tuple[str, int] | None:
    try:
        parts = urlsplit(f"//{netloc}")
        return (parts.hostname or "").lower(), parts.port or DEFAULT_PORTS.get(scheme, 0)
    except ValueError:  # a port that is not a number, a bracket left open
        return None


def cross_origin(origin: str | None, fetch_site: str | None, host: str | None, allowed: frozenset[str]) -> str | None:
    """Why a state-changing request is refused as cross-origin, or None. Allowed: no `Origin` and no `Sec-Fetch-Site`
    (curl, scripts: not a browser), an origin in `allowed`, or an `Origin` whose host and port are the request's own
    `Host` (the dashboard) with `Sec-Fetch-Site` absent, same-origin or none."""
    if origin is None:
        if fetch_site in (None, "same-origin", "none"):
            return None
        return f"Sec-Fetch-Site is {fetch_site}"
    if origin in allowed:
        return None
    try:
        parts = urlsplit(origin) if origin != "null" else None
    except ValueError:
        parts = None
    mine = _host_port(host or "", parts.scheme) if parts and parts.scheme in DEFAULT_PORTS else None
    theirs = _host_port(parts.netloc, parts.scheme) if mine else None
    if mine is None or theirs is None or mine != theirs or not mine[0]:
        return f"Origin {origin[:100]} is not this server's"
    if fetch_site not in (None, "same-origin", "none"):
        return f"Sec-Fetch-Site is {fetch_site}"
    return None


class SameOriginOnly:
    """Answer 403 to a state-changing request (not GET/HEAD/OPTIONS) that a browser sent from another origin: any web
    page the user opens could otherwise pause, resume, cancel or queue jobs, token or no token (docs/server.md)."""

    def __init__(self, app, allowed_origins=()):
        self.app = app
        self.allowed = frozenset(o.rstrip("/") for o in allowed_origins)

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http" and scope["method"] not in SAFE_METHODS:
            headers = {}
            for name, value in scope.get("headers", []):
                headers.setdefault(name, value.decode("latin-1"))
            why = cross_origin(headers.get(b"origin"), headers.get(b"sec-fetch-site"), headers.get(b"host"), self.allowed)
            if why:
                return await send_json(send, 403, f"cross-origin request refused ({why}): this server changes state only "
                                                  "for requests from its own pages or from clients that are not browsers")
        return await self.app(scope, receive, send)


class LoopbackHostOnly:
    """On a loopback bind, answer 421 to a request whose `Host` is not a loopback name: a page of another site whose
    name was re-pointed at 127.0.0.1 (DNS rebinding) is same-origin to the browser, so only the name gives it away."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http":
            host = next((v.decode("latin-1") for k, v in scope.get("headers", []) if k == b"host"), "")
            name = _host_port(host, "http")
            if name is None or not is_loopback(name[0]):
                return await send_json(send, 421, f"this server is bound to loopback and answers only for a loopback host "
                                                  f"name (localhost, 127.0.0.1, [::1]), not {host[:100]!r}")
        return await self.app(scope, receive, send)


def token_checker(token: str | None):
    """A FastAPI dependency: with a token configured, a mutating request must carry `Authorization: Bearer <token>`."""

    def check(request: Request) -> None:
        if token is None:
            return
        header = request.headers.get("authorization", "")
        scheme, _, given = header.partition(" ")
        if scheme.lower() != "bearer" or not hmac.compare_digest(given.strip().encode(), token.encode()):
            raise HTTPException(401, "this server needs `Authorization: Bearer <token>` for requests that change anything",
                                headers={"WWW-Authenticate": "Bearer"})

    return check
