"""What `dfsph serve` logs: uvicorn's lines, and the lab's own (`dfsph.*`: jobs queued, started, ended,
paused, their live parameter changes) through the same handler and format.

The dashboard polls several GET routes every second or so; one access line per poll would bury the
lines that say what happened, so successful GETs log at DEBUG (`--log-level debug` shows them)."""

from __future__ import annotations

import copy
import logging
import threading
import time

from uvicorn.config import LOGGING_CONFIG

from .bounds import LOG_REPEATS, LOG_WINDOW_S

QUIET_METHODS = ("GET", "HEAD")


class ReadsAtDebug(logging.Filter):
    """uvicorn's access record of a successful GET or HEAD, moved down to DEBUG: kept only where the
    access logger is set to DEBUG. Writes, errors and refusals stay at INFO."""

    def filter(self, record: logging.LogRecord) -> bool:
        args = record.args if isinstance(record.args, tuple) else ()
        if len(args) != 5:  # not uvicorn's (client, method, path, http version, status) line
            return True
        method, status = args[1], args[4]
        if method not in QUIET_METHODS or not isinstance(status, int) or status >= 400:
            return True
        record.levelno, record.levelname = logging.DEBUG, "DEBUG"
        return logging.getLogger("uvicorn.access").isEnabledFor(logging.DEBUG)


class RepeatLimiter(logging.Filter):
    """At most `repeats` records of one message (logger and format string) per `window` seconds; the rest are
    counted, and the first record after the window says how many were left out. A flood (a client opening
    connections in a loop, an accept loop out of descriptors) cannot fill the disk with the log."""

    def __init__(self, repeats: int = LOG_REPEATS, window: float = LOG_WINDOW_S):
        super().__init__()
        self.repeats, self.window = repeats, window
        self._seen: dict[tuple, list] = {}  # key → [window start, written, left out]
        self._lock = threading.Lock()

    def filter(self, record: logging.LogRecord) -> bool:
        key = (record.name, str(record.msg))
        now = time.monotonic()
        with self._lock:
            seen = self._seen.get(key)
            if seen is None or now - seen[0] > self.window:
                left_out = seen[2] if seen else 0
                if len(self._seen) > 10_000:  # many distinct messages: forget the old windows
                    self._seen.clear()
                self._seen[key] = [now, 1, 0]
                if left_out:
                    record.msg = f"{record.getMessage()} (and {left_out:,} more like it in the last {self.window:g} s, not written)"
                    record.args = ()
                return True
            if seen[1] < self.repeats:
                seen[1] += 1
                return True
            seen[2] += 1
            return False


def log_config(level: str) -> dict:
    """uvicorn's logging configuration, with the poll filter and the lab's loggers at `level`."""
    config = copy.deepcopy(LOGGING_CONFIG)
    config["filters"] = {"reads_at_debug": {"()": ReadsAtDebug}, "repeats": {"()": RepeatLimiter}}
    config["handlers"]["access"]["filters"] = ["reads_at_debug", "repeats"]
    config["handlers"]["default"]["filters"] = ["repeats"]
    config["loggers"]["dfsph"] = {"handlers": ["default"], "level": level.upper(), "propagate": False}
    # asyncio's accept loop logs each failed accept (out of descriptors): through the same limiter
    config["loggers"]["asyncio"] = {"handlers": ["default"], "level": "WARNING", "propagate": False}
    return config
