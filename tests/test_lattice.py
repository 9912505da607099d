"""A box block's lattice built on the device (solver/lattice.py) is the host lattice: the same points in the same
order and bits, the same carve counts and velocities, and the same State arrays, so a run is what it was."""

import numpy as np
import pytest
import warp as wp

from solver import JobSpec
from solver.lattice import LatticeBlock
from solver.model import Model
from solver.scene_file import SceneDescription
from solver.scene_setup import build_scene
from solver.scenes import build, description_of
from solver.state import State


def _custom(block_hi, velocity=(0.0, 0.0, 0.0), origin=None, tank_hi=(0.6, 0.5, 0.35), clearance=None) -> dict:
    fluid = {"shape": {"type": "box", "lo": [0.0, 0.0, 0.0], "hi": list(block_hi)}, "velocity": list(velocity)}
    if origin is not None:
        fluid["origin"] = list(origin)
    scene = {"kind": "custom", "spacing": 0.05, "container": {"type": "box", "lo": [0, 0, 0], "hi": list(tank_hi)}, "fluids": [fluid]}
    return scene | ({} if clearance is None else {"clearance": clearance})


SCENES = {
    "dam_break": {"kind": "dam_break", "box": [1.2, 0.6, 0.3], "fluid": [0.5, 0.5, 0.3], "spacing": 0.04},
    "moving": _custom((0.3, 0.25, 0.2), velocity=(0.5, -0.25, 0.1)),
    # an offset lattice filling the tank: the points too near its walls are carved away
    "carved": _custom((0.6, 0.4, 0.35), origin=(0.013, -0.02, 0.031), clearance=1.2),
}


@pytest.mark.parametrize("name", sorted(SCENES))
def test_the_device_lattice_is_the_host_lattice(name):
    desc = description_of(JobSpec(scene=SCENES[name]).scene)
    host, kept = build_scene(desc), build_scene(desc, lattice_on_device=True)
    assert isinstance(kept.fluid, LatticeBlock) and isinstance(host.fluid, np.ndarray)
    assert len(kept.fluid) == len(host.fluid) > 0
    assert np.array_equal(np.asarray(kept.fluid), host.fluid)  # same points, same order, same float64 bits
    assert kept.counts == host.counts
    if name == "carved":
        assert host.counts["too_close"] > 0
    hv, kv = host.velocity, kept.fluid.host_velocity()
    assert (hv is None and kv is None) or np.array_equal(hv, kv)


@pytest.mark.parametrize("layout", ["vec3", "vec4", "vec4_kappa"])
@pytest.mark.parametrize("precision", ["fp32", "fp64"])
def test_the_state_filled_on_the_device_is_the_uploaded_one(layout, precision):
    spec = JobSpec(scene=SCENES["moving"], backend={"layout": layout, "precision": precision})
    setup = build(spec.scene, "cpu")
    assert isinstance(setup.fluid, LatticeBlock)
    model = Model(spec, setup, "cpu")
    host = State.initial(model, layout, np.asarray(setup.fluid), setup.fluid.host_velocity(), reserve=7)
    dev = State.initial(model, layout, setup.fluid, None, reserve=7)
    assert dev.capacity == host.capacity == len(setup.fluid) + 7
    for a, b in zip(dev.arrays(), host.arrays()):
        assert a.dtype == b.dtype and np.array_equal(a.numpy(), b.numpy())


def test_a_scene_the_device_cannot_fill_keeps_the_host_lattice():
    two = SceneDescription.model_validate(_custom((0.3, 0.25, 0.2)) | {"fluids": [
        {"shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.2, 0.2, 0.2]}},
        {"shape": {"type": "box", "lo": [0.3, 0, 0], "hi": [0.5, 0.2, 0.2]}}]})
    assert isinstance(build_scene(two, lattice_on_device=True).fluid, np.ndarray)
    wp.synchronize()
