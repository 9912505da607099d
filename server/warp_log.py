"""How much Warp says: its kernel-cache banner and one "Module … load on device" line per kernel
module are INFO messages; the CLI and the server show them only with `-v/--verbose`.

On a host without a GPU, Warp's native library also prints a CUDA-driver warning to stderr from C
(fprintf, not Python's logging or `config.log_level`), so `init_warp` keeps it off by catching file
descriptor 2 while `wp.init()` runs."""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile

import warp as wp

# the line Warp's cuda_util.cpp prints when libcuda.so cannot be loaded: expected on a CPU host
CUDA_DRIVER_WARNING = "Warp CUDA warning: Could not find or load the NVIDIA CUDA driver"


def set_warp_verbose(verbose: bool) -> None:
    # warp 1.19 replaced config.quiet by a log level: quiet = warnings and errors only
    wp.config.log_level = wp.LOG_INFO if verbose else wp.LOG_WARNING


@contextlib.contextmanager
def _native_stderr_without(line_start: str):
    """Catch what is written to fd 2 (C code included) inside the block; pass on every line but those
    starting with `line_start`."""
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no fd 2 (a daemon): nothing to filter
        yield
        return
    try:
        # in memory where the system allows (a server started on a full disk must still start), else a file
        caught = os.fdopen(os.memfd_create("warp-stderr"), "w+b") if hasattr(os, "memfd_create") else tempfile.TemporaryFile()
    except OSError:
        os.close(saved)
        yield
        return
    with caught:
        os.dup2(caught.fileno(), 2)
        try:
            yield
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            caught.seek(0)
            kept = [ln for ln in caught.read().decode(errors="replace").splitlines(keepends=True)
                    if not ln.startswith(line_start)]
            if kept:
                sys.stderr.write("".join(kept))
                sys.stderr.flush()


def init_warp(verbose: bool = False) -> None:
    """Initialise Warp now, at its log level; quiet, the missing-CUDA-driver warning is dropped
    (on a CPU host it is no news: `--device` and /health name the device used)."""
    set_warp_verbose(verbose)
    # the banner is print()ed: stderr, as Warp's other -v lines, since `dfsph run` keeps stdout for its JSON
    with contextlib.redirect_stdout(sys.stderr):
        if verbose:
            wp.init()
            return
        with _native_stderr_without(CUDA_DRIVER_WARNING):
            wp.init()

