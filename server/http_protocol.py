"""uvicorn's HTTP/1.1 protocol with the bounds it lacks: a deadline for a request's headers and one for its body,
and a limit on open connections (docs/server.md, "Bounds").

uvicorn times out only an idle keep-alive connection after a response: a client that opens a connection and sends
nothing, or half its headers, or a body it never finishes, holds a file descriptor for ever, and at the open-files
limit the accept loop fails and logs on every turn. Here a connection is closed when its headers are not complete
`header_timeout` seconds after it opened (or after its first byte past a response), or its body `body_timeout`
seconds after its headers; a connection beyond `max_connections` is closed as soon as it is accepted.
"""

from __future__ import annotations

import logging

from uvicorn.protocols.http.h11_impl import H11Protocol

from .bounds import BODY_TIMEOUT_S, HEADER_TIMEOUT_S, MAX_CONNECTIONS

log = logging.getLogger("dfsph.http")


def bounded_protocol(header_timeout: float = HEADER_TIMEOUT_S, body_timeout: float = BODY_TIMEOUT_S,
                     max_connections: int = MAX_CONNECTIONS) -> type[H11Protocol]:
    """The protocol class for `uvicorn.run(http=...)` with these bounds."""

    class BoundedH11Protocol(H11Protocol):
        _phase: str | None = None  # "headers", "body", or None (the app has the request, or the connection is idle)
        _deadline = None

        def connection_made(self, transport) -> None:
            super().connection_made(transport)
            if len(self.connections) > max_connections:
                log.warning("more than %d connections open: one refused (--max-connections)", max_connections)
                transport.close()
                return
            self._enter("headers")

        def connection_lost(self, exc) -> None:
            self._enter(None)
            super().connection_lost(exc)

        def data_received(self, data: bytes) -> None:
            super().data_received(data)
            cycle = self.cycle
            if cycle is None or cycle.response_complete:
                self._enter("headers")  # the first bytes of the next request: its headers must follow in time
            elif cycle.more_body:
                self._enter("body")
            else:
                self._enter(None)  # the whole request is in: the app's time is its own

        def on_response_complete(self) -> None:
            self._enter(None)  # idle: uvicorn's keep-alive timeout closes it
            super().on_response_complete()

        def _enter(self, phase: str | None) -> None:
            if phase == self._phase:
                return  # a deadline runs from the start of its phase, not from the latest byte (slow drips too)
            if self._deadline is not None:
                self._deadline.cancel()
                self._deadline = None
            self._phase = phase
            if phase is not None and not self.transport.is_closing():
                self._deadline = self.loop.call_later(header_timeout if phase == "headers" else body_timeout,
                                                      self._expired, phase)

        def _expired(self, phase: str) -> None:
            self._deadline = None
            if self._phase != phase or self.transport.is_closing():
                return
            log.warning("a request's %s took more than %g s: connection closed", phase,
                        header_timeout if phase == "headers" else body_timeout)
            self.transport.close()

    return BoundedH11Protocol
