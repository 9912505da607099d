"""How a `dfsph` command starts: Warp on a thread of its own while the command imports what it needs, and, in the
command's own process, the garbage collector held off until those imports are done.

Warp's start (`init_warp`: the CUDA driver's initialisation and the devices' contexts) is native code, which
releases the GIL, so it overlaps the imports of the solver, pydantic's models and the server's modules. On a CUDA
device the same thread then opens the device's primary context (`open_device`), which Warp otherwise opens at the
set-up's first allocation. Nothing may touch Warp's runtime before `ready()` (a second start would race the first);
importing the solver does not. With `verbose` Warp starts in `ready()` instead: the solver's import sets Warp's log
level, and the banner must not race it.

The imports make some 10⁵ objects that live to the process's end; with `hold_gc` no collection walks them while
they are made, and `ready()` freezes them (`gc.freeze`) before collecting again. Only for the command's own process
(`server.cli.entry`): a caller of `main` in a process of its own keeps its collector as it is.
"""

from __future__ import annotations

import gc
import threading

from .warp_log import init_warp, set_warp_verbose


def cuda_device_of(device: str | None) -> str | None:
    """The CUDA device a command's `--device` names or picks (as `solver.simulation.resolve_device` does), or None:
    the CPU, or a name that the command itself refuses with its own message."""
    import warp as wp

    count = wp.get_cuda_device_count()
    if device in (None, "", "auto", "cuda"):
        return "cuda:0" if count > 0 else None
    if device.startswith("cuda:") and device[5:].isdigit() and int(device[5:]) < count:
        return device
    return None


def open_device(device: str | None) -> None:
    """Open the CUDA device's primary context now (native code: the driver's context creation, tenths of a second
    on an H100), not at the set-up's first allocation. Nothing on the CPU; a failure here is the set-up's to report."""
    try:
        name = cuda_device_of(device)
        if name is not None:
            import warp as wp

            wp.get_device(name).context  # noqa: B018 (the property retains the context and makes its streams)
    except Exception:
        pass


class Start:
    def __init__(self, verbose: bool = False, warp: bool = True, hold_gc: bool = False, device: str | None = "cpu"):
        self.verbose, self._error, self._thread = verbose, None, None
        self.device = device
        self._warp_pending = warp
        self._gc_held = hold_gc and gc.isenabled()
        if self._gc_held:
            gc.disable()
        if warp and not verbose:
            self._thread = threading.Thread(target=self._start_warp, name="warp-start", daemon=True)
            self._thread.start()

    def _start_warp(self) -> None:
        try:
            init_warp(self.verbose)
            open_device(self.device)
        except BaseException as e:  # raised again on the command's thread, in `ready()`
            self._error = e

    def ready(self) -> None:
        """The command's imports are done: Warp is up (what its start raised is raised here), the collector back on."""
        if self._gc_held:
            gc.freeze()
            gc.enable()
            self._gc_held = False
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        elif self._warp_pending:
            init_warp(self.verbose)
            open_device(self.device)
        self._warp_pending = False
        if self._error is not None:
            error, self._error = self._error, None
            raise error
        if self.verbose:  # the solver's import lowered the level again: -v shows the module loads
            set_warp_verbose(True)
