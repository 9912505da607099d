"""What `dfsph serve` logs: uvicorn's lines, and the lab's own (`dfsph.*`: jobs queued, started, ended,
paused, their live parameter changes) through the same handler and format.

The dashboard polls several GET routes every second or so; one access line per poll would bury the
lines that say what happened, so successful GETs log at DEBUG (`--log-level debug` shows them)."""

from __future__ import annotations

import copy
import logging

from uvicorn.config import LOGGING_CONFIG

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


def log_config(level: str) -> dict:
    """uvicorn's logging configuration, with the poll filter and the lab's loggers at `level`."""
    config = copy.deepcopy(LOGGING_CONFIG)
    config["filters"] = {"reads_at_debug": {"()": ReadsAtDebug}}
    config["handlers"]["access"]["filters"] = ["reads_at_debug"]
    config["loggers"]["dfsph"] = {"handlers": ["default"], "level": level.upper(), "propagate": False}
    return config
