"""Warm starts: where each pressure solve starts from, as one small object per `SolverParams.warm_start` mode.

Each solve keeps a Δt-independent store of the κ it ended with (`State.ks` for the density solve, `State.kvs`
for the divergence solve); the next step's solve starts from κ/ρ = factor · min(store, cap) · scale where the
mode allows it (docs/solver.md compares the modes, docs/algorithm.md says where they enter the step).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from .config import SolverParams

# SPlisHSPlasH 2.x's warm-start clamps, in its units: κ·ρ0·Δt² (density) and κ·ρ0·Δt (divergence)
WARM_CLAMP_DENSITY = 0.00025
WARM_CLAMP_DIVERGENCE = 0.5
NO_CAP = 1e30


@dataclass(frozen=True)
class WarmStart:
    """One mode. `factor`: fraction of the store a solve starts from; `only_compressed`: only where the source is
    positive (compressed, resp. diverging); `two_sided`: the solve may also lower κ (κ ≥ 0); `blend`: weight of
    this step's κ in the store (1: the store is this step's κ)."""

    factor: float = 1.0
    only_compressed: bool = False
    two_sided: bool = False
    blend: float = 1.0
    clamp_multiple: float = 0.0  # SolverParams.warm_start_clamp: > 0 caps the store at this × SPlisHSPlasH's clamp
    enabled: bool = True

    def own_cap(self, clamp: float) -> float:
        return NO_CAP

    def cap(self, clamp: float) -> float:
        """The cap on the store for a solve whose SPlisHSPlasH clamp is `clamp`."""
        return self.clamp_multiple * clamp if self.clamp_multiple > 0.0 else self.own_cap(clamp)


@dataclass(frozen=True)
class Off(WarmStart):
    """Every solve starts from κ = 0."""

    enabled: bool = False


@dataclass(frozen=True)
class SplishSplash(WarmStart):
    """SPlisHSPlasH 2.x: half the clamped store, only where the particle is compressed (resp. diverging)."""

    factor: float = 0.5
    only_compressed: bool = True

    def own_cap(self, clamp: float) -> float:
        return clamp


@dataclass(frozen=True)
class Paper(WarmStart):
    """The seed paper's CUDA code: the whole store everywhere (its clamp below at −0.5 never acts: κ ≥ 0 here)."""


@dataclass(frozen=True)
class Projected(WarmStart):
    """The whole store, with an under-relaxed two-sided solve that also takes back pressure that is too high."""

    two_sided: bool = True


@dataclass(frozen=True)
class Filtered(WarmStart):
    """filter_scale of an exponential average of κ over steps: the steady pressure without its ringing."""


def warm_start_for(p: SolverParams) -> WarmStart:
    ws = _mode(p)
    if p.warm_start_where == "mode" or not ws.enabled:
        return ws
    return replace(ws, only_compressed=p.warm_start_where == "compressed")


def _mode(p: SolverParams) -> WarmStart:
    c = p.warm_start_clamp
    if p.warm_start == "off":
        return Off(clamp_multiple=c)
    if p.warm_start == "splishsplash":
        return SplishSplash(clamp_multiple=c)
    if p.warm_start == "paper":
        return Paper(clamp_multiple=c)
    if p.warm_start == "projected":
        return Projected(clamp_multiple=c)
    if p.warm_start == "filtered":
        return Filtered(factor=p.filter_scale, blend=p.filter_blend, clamp_multiple=c)
    raise ValueError(f"unknown warm start {p.warm_start!r}")
