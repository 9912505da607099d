"""How much Warp says: its kernel-cache banner and one "Module … load on device" line per kernel
module are INFO messages; the CLI and the server show them only with `-v/--verbose`."""

from __future__ import annotations

import warp as wp


def set_warp_verbose(verbose: bool) -> None:
    # warp 1.19 replaced config.quiet by a log level: quiet = warnings and errors only
    wp.config.log_level = wp.LOG_INFO if verbose else wp.LOG_WARNING
