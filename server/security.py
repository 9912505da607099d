"""Limits and access: a request-body size cap (ASGI middleware) and a bearer token for mutating routes."""

from __future__ import annotations

import hmac
import ipaddress
import json

from fastapi import HTTPException, Request

DEFAULT_MAX_BODY_BYTES = 1 << 20


def is_loopback(host: str) -> bool:
    if host in ("localhost", ""):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class BodySizeLimit:
    """Answer 413 to a body larger than `max_bytes`, whether it says its length up front or streams."""

    def __init__(self, app, max_bytes: int = DEFAULT_MAX_BODY_BYTES):
        self.app = app
        self.max_bytes = max_bytes

    async def _reject(self, send):
        body = json.dumps({"detail": f"request body larger than {self.max_bytes} bytes"}).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})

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
