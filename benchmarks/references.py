"""Published measurements the accuracy cases compare against, and how a run is put in their units.

Surge fronts, Z = z/a against T = t·√(2g/a) (z the front's distance from the column's back wall, a the column's initial
width), as digitised in PySPH's `examples/db_exp_data.py`:

- Martin, J. C. & Moyce, W. J. (1952), "Part IV. An experimental study of the collapse of liquid columns on a rigid
  horizontal plane", Phil. Trans. R. Soc. Lond. A 244, 312–324, Fig. 3: the column twice as high as wide (n² = 2),
  a = 2.25 in;
- Koshizuka, S. & Oka, Y. (1996), "Moving-particle semi-implicit method for fragmentation of incompressible fluid",
  Nucl. Sci. Eng. 123, 421–434: the square column (n² = 1), the seed paper's dam break.

The residual column's height (Martin & Moyce's Fig. 4) has no digitised series here: the accuracy suite reports the
simulated height H/H0 at T = 1, 2, 3 without a measured value beside it.
"""

from __future__ import annotations

import math

import numpy as np

FRONT_DATA = {
    2: ("Martin & Moyce 1952, Fig. 3, n² = 2", np.array([
        (0.832, 1.217), (1.219, 1.474), (1.997, 2.292), (2.547, 2.995), (3.345, 4.134), (4.034, 4.944), (4.418, 5.881),
        (5.091, 6.980), (5.685, 7.945), (6.306, 8.966), (6.822, 9.986), (7.439, 10.963), (8.031, 11.977), (8.633, 13.005),
        (9.237, 13.970)])),
    1: ("Koshizuka & Oka 1996, n² = 1", np.array([
        (0.0, 1.000), (0.381, 1.111), (0.769, 1.252), (1.153, 1.505), (1.537, 1.892), (1.935, 2.241), (2.323, 2.615),
        (2.719, 3.003), (3.096, 3.624)])),
}


def front_curve(t: np.ndarray, x: np.ndarray, a: float) -> tuple[np.ndarray, np.ndarray]:
    """(T, Z) of a run's surge front."""
    return t * math.sqrt(2 * 9.81 / a), x / a


def front_over_measured(t, x, a: float, n2: int, x_max: float) -> float | None:
    """Mean of Z_sim / Z_measured over the measured range of T, while the front is short of the far wall (0.9 of it)."""
    if n2 not in FRONT_DATA:
        return None
    data = FRONT_DATA[n2][1]
    T, Z = front_curve(np.asarray(t), np.asarray(x), a)
    ok = (T >= data[0, 0]) & (T <= data[-1, 0]) & (np.asarray(x) < 0.9 * x_max)
    if not ok.any():
        return None
    return float(np.mean(Z[ok] / np.interp(T[ok], data[:, 0], data[:, 1])))


def curve_distance(c1, c2) -> float:
    """Mean |Z1 − Z2| over the T both curves cover (the second interpolated at the first's times)."""
    (T1, Z1), (T2, Z2) = c1, c2
    ok = (T1 >= T2[0]) & (T1 <= T2[-1])
    return float(np.mean(np.abs(Z1[ok] - np.interp(T1[ok], T2, Z2)))) if ok.any() else float("nan")


def column_height(x: np.ndarray, a: float, spacing: float) -> float:
    """The residual column's height at the back wall: the 95th percentile of y among particles within a/10 of it
    (a percentile, so that one splashed particle does not set it)."""
    near = x[:, 0] < max(0.1 * a, 1.5 * spacing)
    return float(np.percentile(x[near, 1], 95)) + 0.5 * spacing if near.any() else 0.0
