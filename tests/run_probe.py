"""`python tests/run_probe.py REPORT.json ARGS…`: `dfsph ARGS…` in this process (`server.cli.main`), then a JSON report of what it
imported and what it did with Warp: the modules in `sys.modules` (and which thread imported meshio), how many times Warp's runtime was built, and each
Warp module the run created with whether it was loaded on a device (tests/test_run_start.py)."""

from __future__ import annotations

import json
import sys

RUNTIMES = []
IMPORTED_ON = {}  # watched module → the name of the thread that imported it


class _WatchImports:
    """First on `sys.meta_path`: notes which thread imports each watched module, and finds nothing itself."""

    WATCHED = ("meshio",)

    def find_spec(self, name, path=None, target=None):
        if name in self.WATCHED:
            import threading

            IMPORTED_ON.setdefault(name, threading.current_thread().name)
        return None


def _count_runtimes() -> None:
    import warp._src.context as context

    built = context.Runtime.__init__

    def counted(self, *args, **kw):
        RUNTIMES.append(1)
        built(self, *args, **kw)

    context.Runtime.__init__ = counted


def _report(path: str) -> None:
    report = {"modules": sorted(sys.modules), "runtimes": len(RUNTIMES), "warp_modules": {}, "imported_on": IMPORTED_ON}
    context = sys.modules.get("warp._src.context")
    if context is not None:
        report["warp_modules"] = {name: bool(m.execs) for name, m in context.user_modules.items()}
    with open(path, "w") as f:
        json.dump(report, f)


if __name__ == "__main__":
    out, argv = sys.argv[1], sys.argv[2:]
    sys.meta_path.insert(0, _WatchImports())
    _count_runtimes()  # imports warp itself: the report then tells what the command imported beside it
    from server.cli import main

    code = main(argv, own_process=True)  # as `entry` runs it, which then ends the process before any report
    _report(out)
    sys.exit(code)
