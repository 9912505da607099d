"""`python tests/run_probe.py REPORT.json ARGS…`: `dfsph ARGS…` in this process (`server.cli.main`), then a JSON report of what it
imported and what it did with Warp: the modules in `sys.modules`, how many times Warp's runtime was built, and each
Warp module the run created with whether it was loaded on a device (tests/test_run_start.py)."""

from __future__ import annotations

import json
import sys

RUNTIMES = []


def _count_runtimes() -> None:
    import warp._src.context as context

    built = context.Runtime.__init__

    def counted(self, *args, **kw):
        RUNTIMES.append(1)
        built(self, *args, **kw)

    context.Runtime.__init__ = counted


def _report(path: str) -> None:
    report = {"modules": sorted(sys.modules), "runtimes": len(RUNTIMES), "warp_modules": {}}
    context = sys.modules.get("warp._src.context")
    if context is not None:
        report["warp_modules"] = {name: bool(m.execs) for name, m in context.user_modules.items()}
    with open(path, "w") as f:
        json.dump(report, f)


if __name__ == "__main__":
    out, argv = sys.argv[1], sys.argv[2:]
    _count_runtimes()  # imports warp itself: the report then tells what the command imported beside it
    from server.cli import main

    code = main(argv, own_process=True)  # as `entry` runs it, which then ends the process before any report
    _report(out)
    sys.exit(code)
