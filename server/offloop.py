"""Routes whose work grows with their body run off the event loop, so `/health` and every other request keep
answering while a large scene or mesh is checked.

FastAPI validates a body (and with it the scene's checks: meshes, layout, overlap) on the event loop, before a
sync route is handed to the thread pool. `OffLoopRoute` reads the body on the loop (the body limits and timeouts
apply there), then runs the whole handler, validation included, in a worker thread on an event loop of its own;
the response is sent back on the server's loop. At most `CHECK_THREADS` such requests run at once (server/bounds.py),
the rest wait their turn, so many large requests cannot take all the memory together.
"""

from __future__ import annotations

import asyncio
import contextvars

import anyio
from anyio.lowlevel import RunVar
from fastapi.routing import APIRoute
from starlette.requests import Request

from .bounds import CHECK_THREADS

_limiter: RunVar[anyio.CapacityLimiter] = RunVar("dfsph_check_threads")


def _checks() -> anyio.CapacityLimiter:
    try:
        return _limiter.get()
    except LookupError:  # one per event loop: a limiter belongs to the loop it is made in
        _limiter.set(anyio.CapacityLimiter(CHECK_THREADS))
        return _limiter.get()


class OffLoopRoute(APIRoute):
    """A route with a request body: its handler, validation included, in a worker thread."""

    def get_route_handler(self):
        handler = super().get_route_handler()
        if self.body_field is None:  # nothing input-sized to validate: stays on the loop
            return handler

        async def off_loop(request: Request):
            await request.body()  # read here: the handler in the thread finds it cached and never calls `receive`
            context = contextvars.copy_context()  # the mesh-folder rule and the like travel with the request
            return await anyio.to_thread.run_sync(context.run, asyncio.run, handler(request), limiter=_checks())

        return off_loop
