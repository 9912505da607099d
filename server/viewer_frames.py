"""Frames for the viewer: a fixed subset of the fluid, gathered and quantised on the device by the solver.

`Simulation.frames(n)` (solver/frames.py) does the work: one kernel gathers the chosen particles by id, casts
their positions to float16 and computes the colour scalar; only those bytes cross to the host.
"""

from solver.frames import SCALARS as COLOR_MODES
from solver.frames import UNITS, Frame, FrameSource, choose_ids

__all__ = ["COLOR_MODES", "UNITS", "Frame", "FrameGatherer", "choose_ids"]


def FrameGatherer(sim, max_points: int) -> FrameSource:  # noqa: N802 (the viewer's name for the solver's frame source)
    """The solver's frame source for `sim`, showing at most `max_points` particles."""
    return sim.frames(max_points)
