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
    """The plots of the job shown: made once in the GUI, fed from `History` at ≤ a few Hz.

    A new job reuses them (`start`) rather than removing and adding components: viser's client applies
    the updates of a message batch after its removals, so an update queued just before a removal would
    land on a component it no longer has. A job with fewer measured solids hides the plots it does not use.
    """

    # the solids' plots first, in pairs (force, torque); the solver's after them
    ITERATIONS_ORDER, MS_ORDER = 10_000.0, 10_001.0

    def __init__(self, gui, solids: list[dict], max_points: int = 2000):
        self.max_points = max_points
        self._lock = threading.Lock()  # start (worker thread) against publish (publisher thread)
        self.solid_plots: list[tuple] = []  # (force, torque) handles, as many as the most solids a job measured
        empty = (np.zeros(0), np.zeros(0))
        with gui.add_folder("Plots") as self._folder:
            self.iterations = gui.add_uplot(
                data=empty + (np.zeros(0),),
                series=(X_STEP, _series("density", COLORS[0]), _series("divergence", COLORS[1])),
                title="solver iterations per step", scales={"x": {"time": False}}, aspect=1.6, order=self.ITERATIONS_ORDER)
            self.ms = gui.add_uplot(
                data=empty, series=(X_STEP, _series("ms per step", COLORS[2])),
                title="ms per step", scales={"x": {"time": False}}, aspect=1.6, order=self.MS_ORDER)
        self._gui = gui
        self.start(solids)

    def start(self, solids: list[dict]) -> None:
        """Plots for a new job: its measured solids, an empty history."""
        # force on measured solids, y component against buoyancy, and the torque about each one's centre
        measured = [s for s in solids if s.get("buoyancy") is not None and s.get("measured", True)]
        cols = ["step", "ms_total", "density_iterations", "divergence_iterations"]
        for s in measured:
            cols.append(f"force_{s['name']}_y")
            cols += [f"torque_{s['name']}_{a}" for a in "xyz"]
        with self._lock:
            while len(self.solid_plots) < len(measured):
                self.solid_plots.append(self._add_solid_plots(len(self.solid_plots)))
            for k, (force, torque) in enumerate(self.solid_plots):
                shown = k < len(measured)
                if shown:
                    s = measured[k]
                    force.title = f"force on {s['name']}"
                    force.series = (X_STEP, _series(f"F_y on {s['name']} [N]", COLORS[k % 5]),
                                    _series(f"buoyancy ρ0·g·V = {s['buoyancy']:.4g} N", "#777777", dash=True))
                    torque.title = f"torque on {s['name']} about its centre"
                force.visible = torque.visible = shown
            self.solids = measured
            self.history = History(cols, self.max_points)
            self._sent_version = -1  # the new job's (empty) history replaces the last job's curves

    def _add_solid_plots(self, k: int) -> tuple:
        empty = (np.zeros(0), np.zeros(0))
        with self._folder:
            force = self._gui.add_uplot(data=empty + (np.zeros(0),), series=(X_STEP, _series("F_y [N]", COLORS[k % 5]),
                                        _series("buoyancy [N]", "#777777", dash=True)),
                                        scales={"x": {"time": False}}, aspect=1.6, order=2.0 * k)
            torque = self._gui.add_uplot(data=empty + (np.zeros(0),) * 2,
                                         series=(X_STEP, *(_series(f"τ_{a} [N·m]", COLORS[j]) for j, a in enumerate("xyz"))),
                                         scales={"x": {"time": False}}, aspect=1.6, order=2.0 * k + 1)
        return force, torque

    def record(self, row: dict) -> None:
        self.history.append(row)

    def publish(self) -> bool:
        """Send the history to the plots if it changed; returns whether anything was sent."""
        with self._lock:
            history = self.history
            if history.version == self._sent_version:
                return False
            self._sent_version = history.version
            a = dict(zip(history.columns, history.arrays()))
            step = a["step"]
            for s, (force, torque) in zip(self.solids, self.solid_plots):
                force.data = (step, a[f"force_{s['name']}_y"], np.full_like(step, s["buoyancy"]))
                torque.data = (step, *(a[f"torque_{s['name']}_{c}"] for c in "xyz"))
            self.iterations.data = (step, a["density_iterations"], a["divergence_iterations"])
            self.ms.data = (step, a["ms_total"])
            return True
