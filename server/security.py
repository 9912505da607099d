"""Limits and access: a request-body size cap and a last-resort error answer (ASGI middleware), and a bearer
token for mutating routes."""

from __future__ import annotations

import hmac
import ipaddress
import json
import logging

from fastapi import HTTPException, Request
from starlette.exceptions import HTTPException as StarletteHTTPException

log = logging.getLogger("dfsph.app")

DEFAULT_MAX_BODY_BYTES = 1 << 20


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


class LastResort:
    """A bug in a route answers 500 with a one-line detail instead of reaching the ASGI server, which would also
    close the client's keep-alive connection. Bad input never gets here: the routes' validation answers 4xx."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        started = False

        async def tracked_send(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, tracked_send)
        except StarletteHTTPException:
            raise  # BodySizeLimit's 413, raised inside the body read, is answered further out
        except Exception as e:
            log.exception("%s %s failed", scope.get("method"), scope.get("path"))
            if started:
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

        started = False

        async def tracked_send(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, counted_receive, tracked_send)
        except HTTPException:
            if not started:
                await self._reject(send)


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
