"""Colour maps for the particle scalar: a lookup table per mode and a slowly adapting range."""

from __future__ import annotations

import numpy as np


def _lut(stops: list[tuple[float, tuple[int, int, int]]]) -> np.ndarray:
    t = np.linspace(0.0, 1.0, 256)
    pos = [p for p, _ in stops]
    return np.stack([np.interp(t, pos, [c[k] for _, c in stops]) for k in range(3)], axis=1).astype(np.uint8)


# sequential (speed, pressure): dark blue → cyan → yellow; diverging (density error): blue → white → red
SEQUENTIAL = _lut([(0.0, (30, 40, 120)), (0.35, (30, 140, 200)), (0.7, (120, 210, 160)), (1.0, (250, 230, 60))])
DIVERGING = _lut([(0.0, (40, 70, 200)), (0.5, (235, 235, 235)), (1.0, (200, 40, 40))])


class ColorScale:
    """Maps a scalar to RGB. The range follows the data's 2nd–98th percentiles but moves smoothly,
    so colours don't pulse from frame to frame; density error is symmetric around 0."""

    def __init__(self, mode: str):
        self.mode = mode
        self.lo: float | None = None
        self.hi: float | None = None

    def _target(self, s: np.ndarray) -> tuple[float, float]:
        s = s[np.isfinite(s)]
        if s.size == 0:
            return 0.0, 1.0
        if self.mode == "density error":
            a = float(np.percentile(np.abs(s), 98)) or 1e-6
            return -a, a
        lo = 0.0 if self.mode == "speed" else float(np.percentile(s, 2))
        hi = float(np.percentile(s, 98))
        return lo, hi if hi > lo else lo + 1e-6

    def colors(self, s: np.ndarray) -> np.ndarray:
        lo, hi = self._target(s)
        if self.lo is None:
            self.lo, self.hi = lo, hi
        else:
            self.lo += 0.3 * (lo - self.lo)
            self.hi += 0.3 * (hi - self.hi)
        span = max(self.hi - self.lo, 1e-12)
        idx = np.clip((s - self.lo) * (255.0 / span), 0, 255)
        idx = np.nan_to_num(idx, nan=0.0).astype(np.uint8)
        lut = DIVERGING if self.mode == "density error" else SEQUENTIAL
        return lut[idx]
