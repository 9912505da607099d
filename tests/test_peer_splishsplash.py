"""benchmarks/peer_splishsplash.py without SPlisHSPlasH: the lab's run stepped as the comparisons read it, the worker's
run through a stand-in for its Python (its command line and NPZ file), and the rows' shared fields."""

import json
import stat
import sys

import numpy as np
import pytest

from benchmarks import peer_splishsplash as ps
from solver.simulation import Simulation
from tests.server_util import TINY


def test_the_lab_run_keeps_positions_at_every_mark_and_each_steps_iterations():
    sim = Simulation(TINY | {"steps": 5}, device="cpu")
    snaps, its = ps.run_lab(sim, 5, 2, per_step=lambda s: {"time": s.time})
    assert sorted(snaps) == [2, 4] == list(ps.marks(5, 2))
    assert snaps[4].shape == (125, 3) and not np.array_equal(snaps[2], snaps[4])  # the fluid settles between them
    assert len(its["density"]) == len(its["divergence"]) == 5 and min(its["density"]) >= 1
    assert its["time"] == pytest.approx([0.003 * k for k in range(1, 6)], rel=1e-6)  # per_step's values, after each step
    w = ps.window_iterations(its, 4, 2)
    assert w == {"density_iterations": np.mean(its["density"][2:4]), "divergence_iterations": np.mean(its["divergence"][2:4])}


STAND_IN = """#!{python}
# stands in for the Python that has pysplishsplash: checks the worker's arguments, writes what the worker writes
import json, sys
import numpy as np
worker, scene, out = sys.argv[1:4]
opts = dict(zip(sys.argv[4::2], sys.argv[5::2]))
assert worker.endswith("peer_splishsplash_worker.py") and json.load(open(scene))["Configuration"]["timeStepSize"] == 0.002
steps, marks = int(opts["--steps"]), [int(k) for k in opts["--snapshot-steps"].split(",")]
np.savez(out, it_density=np.arange(steps) + 2, it_divergence=np.ones(steps), active=np.full(steps, 7) + np.arange(steps),
         **{{f"x_{{k}}": np.full((7, 3), k, np.float32) for k in marks}})
"""


def test_the_splishsplash_run_hands_the_worker_its_scene_and_marks_and_reads_its_positions_back(tmp_path):
    python = tmp_path / "python"
    python.write_text(STAND_IN.format(python=sys.executable))
    python.chmod(python.stat().st_mode | stat.S_IXUSR)
    snaps, its = ps.run_splishsplash(str(python), {"Configuration": {"timeStepSize": 0.002}}, 6, 3)
    assert sorted(snaps) == [3, 6] and snaps[6].dtype == np.float64 and np.all(snaps[3] == 3.0)
    assert its["density"] == list(range(2, 8)) and its["active"] == list(range(7, 13)) and len(its["divergence"]) == 6
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"Configuration": {"timeStepSize": 0.002}}))
    assert sorted(ps.run_splishsplash(str(python), scene, 4, 4, obstacle=0)[0]) == [4]  # a file as it is


def test_the_rows_share_machine_commit_command_and_date_and_go_to_the_comparisons_file(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("DFSPH_COMMIT", "abc1234")
    monkeypatch.setattr(ps, "RESULTS", tmp_path)
    rows = ps.PeerRows("peer_open_floor", "open-floor", "r=0.025")
    rows.add("peer.open_floor_lab.front_t0.1", 0.5, "m")
    rows.add("peer.open_floor_splishsplash.front_t0.1", 0.6, "m")
    assert rows.write(["| t | front |", "| 0.1 | 0.5 / 0.6 |"]) == 0
    assert capsys.readouterr().out == "| t | front |\n| 0.1 | 0.5 / 0.6 |\n"
    written = [json.loads(line) for line in (tmp_path / "peer" / "open-floor-abc1234.jsonl").read_text().splitlines()]
    assert [r["value"] for r in written] == [0.5, 0.6]
    assert {(r["commit"], r["run"], r["size"], r["device"], r["date"]) for r in written} == {
        ("abc1234", "open-floor-abc1234", "r=0.025", "cpu", written[0]["date"])}
    assert written[0]["command"].startswith("python -m benchmarks.peer_open_floor")
