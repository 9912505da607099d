"""SPlisHSPlasH's dense block lattices (`FluidBlocks[].denseMode` 1 and 2): the particles SPlisHSPlasH 2.19 itself puts
there, one per d³ as on the cubic lattice, and a run of them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from solver.config import JobSpec
from solver.kernels import reference_w
from solver.scene_setup import build_scene
from solver.simulation import Simulation
from solver.splishsplash import job_with_translated_scene
from solver.splishsplash.lattices import dense_block

SCENES = Path(__file__).parent / "splishsplash" / "Scenes"
# SPlisHSPlasH 2.19's initial positions of tests/splishsplash/Scenes/DenseBlocks.json (a block of denseMode 1, scaled and
# moved, and one of denseMode 2), float32 as its wheel holds them:
#   benchmarks/peer_splishsplash_count.py tests/splishsplash/Scenes/DenseBlocks.json --positions OUT.npy
REFERENCE = Path(__file__).parent / "reference" / "splishsplash_dense_blocks.npy"


def dense_scene(radius: float | None = None) -> dict:
    data = json.loads((SCENES / "DenseBlocks.json").read_text())
    if radius is not None:
        data["Configuration"]["particleRadius"] = radius
    return data


def spec_of(data: dict) -> JobSpec:
    return JobSpec.model_validate(job_with_translated_scene(data, str(SCENES)))


def _sorted(x: np.ndarray) -> np.ndarray:
    return x[np.lexsort(np.round(x, 4).T[::-1])]


def test_dense_blocks_hold_the_particles_splishsplash_puts_there():
    s = spec_of(dense_scene())
    assert [f.shape.type for f in s.scene.fluids] == ["particles", "particles"]
    assert [len(f.shape.positions) for f in s.scene.fluids] == [1176, 1170]  # SPlisHSPlasH's per block (split at x = 0)
    built = build_scene(s.scene)
    ref = np.load(REFERENCE).astype(np.float64)
    assert len(built.fluid) == len(ref) == 2346
    assert built.counts["inside"] == 0 and built.counts["too_close"] == 0
    assert np.abs(_sorted(built.fluid) - _sorted(ref)).max() < 2e-7  # the same single-precision positions


# SPlisHSPlasH 2.19's counts for single blocks (one scene each, measured with its wheel): mode, r, start, end, count
MEASURED = [
    (1, 0.02, (0.269, 0.166, -0.046), (0.701, 0.839, 0.183), 544),
    (1, 0.025, (0.023, 0.061, 0.173), (0.475, 0.226, 0.737), 162),
    (1, 0.025, (0.025, 0.194, -0.204), (0.714, 0.873, 0.345), 1386),
    (1, 0.03, (0.196, 0.049, 0.096), (0.359, 0.569, 0.751), 0),  # too thin in x: left out
    (2, 0.03, (-0.245, 0.038, 0.137), (0.049, 0.352, 0.735), 72),
    (2, 0.02, (-0.21, 0.085, 0.102), (0.091, 0.597, 0.561), 660),
    (2, 0.03, (-0.017, 0.021, -0.236), (0.56, 0.346, 0.422), 350),
    (2, 0.03, (-0.069, 0.165, 0.183), (0.128, 0.455, 0.674), 0),
]


@pytest.mark.parametrize("mode,radius,lo,hi,count", MEASURED)
def test_the_counts_per_block_are_splishsplashs(mode, radius, lo, hi, count):
    x = dense_block(mode, np.asarray(lo, dtype=np.float32), np.asarray(hi, dtype=np.float32), 2 * radius)
    assert len(x) == count
    if count:  # inside the block, at least one spacing in from its lower faces
        assert np.all(x.min(0) >= np.asarray(lo) + 2 * radius - 1e-6) and np.all(x.max(0) < np.asarray(hi))


@pytest.mark.parametrize("mode", [1, 2])
def test_each_lattice_holds_one_particle_per_spacing_cubed_so_it_starts_at_rest(mode):
    d = 0.05
    x = dense_block(mode, np.zeros(3, dtype=np.float32), np.ones(3, dtype=np.float32), d)
    inner = x[np.all(np.abs(x - x.mean(0)) < 0.2, axis=1)]
    rho = [reference_w(np.linalg.norm(x - p, axis=1), 2 * d).sum() * d**3 for p in inner]  # ρ/ρ0 with m = ρ0 d³
    assert len(inner) > 100
    assert 0.995 < min(rho) and max(rho) < 1.0  # 0.9990 (mode 1), 0.9981 (mode 2); the cubic lattice 0.99997


def test_a_scene_of_dense_blocks_runs_and_starts_without_compression():
    data = dense_scene(0.04)
    data["FluidBlocks"][1]["initialVelocity"] = [0.0, 0.0, 0.5]
    s = spec_of(data)
    sim = Simulation(s, device="cpu")
    n0 = sum(len(f.shape.positions) for f in s.scene.fluids)
    recs = [sim.step() for _ in range(10)]
    assert recs[0].fluid == n0 and recs[-1].lost == 0
    assert recs[0].density_error <= s.params.density_threshold and recs[0].density_iterations == s.params.min_density_iterations
    v = sim.snapshot()["v"][:n0]
    assert np.mean(v[:, 1]) < -0.05  # falling under gravity
    moving = v[:, 2] > 0.25  # the second block's own velocity, kept
    assert 0 < moving.sum() < n0
