"""benchmarks/studies/ is frozen: no file is added (a new measurement is a suite case; its README says which suite case
now measures what each study did)."""

from pathlib import Path

STUDIES = Path(__file__).resolve().parents[1] / "benchmarks" / "studies"
FROZEN = (
    "README.md",
    "advance_check.py",
    "at_rest_defaults.py",
    "common.py",
    "dam_analogue.py",
    "defaults_probe.py",
    "feature_cost.py",
    "gpu_check.py",
    "kernel_profile.py",
    "paper_experiments.py",
    "paper_tables.py",
    "pareto.py",
    "pass_micro.py",
    "pinned_variants.py",
    "server_polling.py",
    "sphere_closure.py",
    "sphere_depth.py",
    "sphere_fastest.py",
    "sphere_pressure_profile.py",
    "sphere_profile.py",
    "sphere_putbacks.py",
    "sphere_setup.py",
    "sphere_states.py",
    "step_time.py",
    "storage_compare.py",
    "stress.py",
    "viewer_clients.py",
    "warmstart.py",
    "warmstart_report.py",
    "whole_run.py",
    "whole_run_table.py",
)


def test_no_study_is_added():
    added = sorted({p.name for p in STUDIES.iterdir() if p.name != "__pycache__"} - set(FROZEN))
    assert added == [], f"new files in benchmarks/studies/ (frozen: add a suite case instead): {added}"
