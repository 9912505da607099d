"""Live plots of a job in viser's GUI (uPlot): force on each solid, solver iterations, ms per step.

uPlot handles re-send their whole data on every update (8 bytes a point a series), so the
history is bounded: `History` keeps at most `max_points` rows by halving the resolution of
the older half whenever it fills up (recent steps stay at full resolution).
"""

from __future__ import annotations

import threading

import numpy as np


class History:
    """Rows of floats, at most `max_points`, decimating the oldest half when full."""

    def __init__(self, columns: list[str], max_points: int = 2000):
        self.columns = list(columns)
        self.max_points = max(4, int(max_points))
        self._rows: list[tuple[float, ...]] = []
        self._lock = threading.Lock()  # appended by the worker thread, read by the publisher
        self.version = 0

    def append(self, row: dict) -> None:
        values = tuple(float(row.get(c, np.nan)) for c in self.columns)
        with self._lock:
            self._rows.append(values)
            if len(self._rows) > self.max_points:
                half = len(self._rows) // 2
                self._rows = self._rows[:half:2] + self._rows[half:]
            self.version += 1

    def __len__(self) -> int:
        return len(self._rows)

    def arrays(self) -> tuple[np.ndarray, ...]:
        with self._lock:
            rows = list(self._rows)
        if not rows:
            return tuple(np.zeros(0) for _ in self.columns)
        a = np.asarray(rows, dtype=np.float64)
        return tuple(a[:, k].copy() for k in range(a.shape[1]))


def _series(label: str, color: str, dash: bool = False) -> dict:
    s = {"label": label, "stroke": color, "width": 1.5}
    if dash:
        s["dash"] = [6, 4]
    return s


X_STEP = {"label": "step"}
COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e"]


class JobPlots:
    """The plots of one job: created in the GUI at job start, fed from `History` at ≤ a few Hz."""

    def __init__(self, gui, solids: list[dict], max_points: int = 2000):
        # force on measured solids, y component against buoyancy, and the torque about each one's centre
        self.solids = [s for s in solids if s.get("buoyancy") is not None and s.get("measured", True)]
        cols = ["step", "ms_total", "density_iterations", "divergence_iterations"]
        for s in self.solids:
            cols.append(f"force_{s['name']}_y")
            cols += [f"torque_{s['name']}_{a}" for a in "xyz"]
        self.history = History(cols, max_points)
        self._sent_version = -1
        empty = (np.zeros(0), np.zeros(0))
        self.handles = {}
        with gui.add_folder("Plots"):
            for k, s in enumerate(self.solids):
                self.handles[f"force_{s['name']}"] = gui.add_uplot(
                    data=empty + (np.zeros(0),),
                    series=(X_STEP, _series(f"F_y on {s['name']} [N]", COLORS[k % 5]),
                            _series(f"buoyancy ρ0·g·V = {s['buoyancy']:.4g} N", "#777777", dash=True)),
                    title=f"force on {s['name']}", scales={"x": {"time": False}}, aspect=1.6)
                self.handles[f"torque_{s['name']}"] = gui.add_uplot(
                    data=empty + (np.zeros(0),) * 2,
                    series=(X_STEP, *(_series(f"τ_{a} [N·m]", COLORS[j]) for j, a in enumerate("xyz"))),
                    title=f"torque on {s['name']} about its centre", scales={"x": {"time": False}}, aspect=1.6)
            self.handles["iterations"] = gui.add_uplot(
                data=empty + (np.zeros(0),),
                series=(X_STEP, _series("density", COLORS[0]), _series("divergence", COLORS[1])),
                title="solver iterations per step", scales={"x": {"time": False}}, aspect=1.6)
            self.handles["ms"] = gui.add_uplot(
                data=empty, series=(X_STEP, _series("ms per step", COLORS[2])),
                title="ms per step", scales={"x": {"time": False}}, aspect=1.6)

    def record(self, row: dict) -> None:
        self.history.append(row)

    def publish(self) -> bool:
        """Send the history to the plots if it changed; returns whether anything was sent."""
        if self.history.version == self._sent_version:
            return False
        self._sent_version = self.history.version
        a = dict(zip(self.history.columns, self.history.arrays()))
        step = a["step"]
        for s in self.solids:
            fy = a[f"force_{s['name']}_y"]
            self.handles[f"force_{s['name']}"].data = (step, fy, np.full_like(step, s["buoyancy"]))
            self.handles[f"torque_{s['name']}"].data = (step, *(a[f"torque_{s['name']}_{c}"] for c in "xyz"))
        self.handles["iterations"].data = (step, a["density_iterations"], a["divergence_iterations"])
        self.handles["ms"].data = (step, a["ms_total"])
        return True
