"""benchmarks/device-wheels.sh offline: pip's downloads faked, the packing, stash.sh and install.sh run in a scratch repo."""

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# stands in for `python3 -m pip download`: one small importable wheel per requirement (and numpy, which the
# script must leave out); every other python3 call goes to the real interpreter
FAKE_DOWNLOAD = textwrap.dedent('''
    import os, random, sys, zipfile
    from pathlib import Path
    args, dest, specs = sys.argv[1:], None, []
    valued = {"-d", "--python-version", "--implementation", "--platform"}
    it = iter(args)
    for a in it:
        if a in valued:
            v = next(it)
            dest = v if a == "-d" else dest
        elif not a.startswith("-"):
            specs.append(a)
    for spec in specs + ["numpy==2.0.0"]:
        name, _, version = spec.partition("==")
        dist, mod = name.replace("-", "_"), name.replace("-lang", "").replace("-", "_")
        version = version or "1.0"
        whl = Path(dest) / f"{dist}-{version}-py3-none-any.whl"
        with zipfile.ZipFile(whl, "w") as z:
            z.writestr(f"{mod}/__init__.py", f"__version__ = '{version}'\\n")
            z.writestr(f"{mod}/tests/big.bin", "x" * 4096)
            if name in ("ray", "warp-lang"):  # FAKE_BIG_BYTES of incompressible data, for the cut between the halves
                z.writestr(f"{mod}/payload.bin", random.randbytes(int(os.environ.get("FAKE_BIG_BYTES", "0"))))
            info = f"{dist}-{version}.dist-info"
            z.writestr(f"{info}/METADATA", f"Metadata-Version: 2.1\\nName: {name}\\nVersion: {version}\\n")
            z.writestr(f"{info}/WHEEL", "Wheel-Version: 1.0\\nGenerator: fake\\nRoot-Is-Purelib: true\\nTag: py3-none-any\\n")
            z.writestr(f"{info}/RECORD", "")
''')


@pytest.fixture
def scratch(tmp_path):
    repo = tmp_path / "repo"
    (repo / "benchmarks").mkdir(parents=True)
    shutil.copy(ROOT / "benchmarks" / "device-wheels.sh", repo / "benchmarks")
    shutil.copy(ROOT / "pyproject.toml", repo)
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    bin_ = tmp_path / "bin"
    bin_.mkdir()
    (tmp_path / "fake_download.py").write_text(FAKE_DOWNLOAD)
    shim = bin_ / "python3"
    # `python3 -c` (the scripts' import checks) without site-packages: this venv has warp and ray, a bare device does not
    shim.write_text(f'#!/usr/bin/env bash\nif [[ $1 == -m && $2 == pip && $3 == download ]]; then shift 3; '
                    f'exec {sys.executable} {tmp_path / "fake_download.py"} "$@"; fi\n'
                    f'if [[ $1 == -c ]]; then exec {sys.executable} -S "$@"; fi\nexec {sys.executable} "$@"\n')
    shim.chmod(0o755)
    env = {"PATH": f"{bin_}:/usr/bin:/bin", "HOME": str(tmp_path), "XDG_CACHE_HOME": str(tmp_path / "cache"),
           "DEVICE_TMP": str(tmp_path / "device_tmp")}
    return repo, env


def sh(cmd, repo, env, **kw):
    return subprocess.run(["bash", "-c", cmd], cwd=repo, env=env | kw, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("args, prefix, module, version, repacked", [
    ("httpx", "p", "warp", "1.19.0", True),  # warp's wheel is over two halves: xz (half limit 0 here, so any wheel is)
    ("--package ray fastapi", "ray", "ray", "2.60.0", False),
])
def test_a_package_travels_in_two_halves_and_installs_with_its_extras(scratch, args, prefix, module, version, repacked):
    repo, env = scratch
    half = "0" if repacked else "50"
    r = sh(f"bash benchmarks/device-wheels.sh {args}", repo, env, HALF_MAX_MIB=half)
    assert r.returncode == 0, r.stderr
    one, two = repo / ".device" / f"{prefix}1", repo / ".device" / f"{prefix}2"
    assert (one / "part00").stat().st_size > 0 and (two / "part01").stat().st_size > 0
    wheels = sorted(p.name.split("-")[0] for p in (two / "wheels").iterdir())
    assert "numpy" not in wheels and "pydantic" in wheels and (args.split()[-1] in wheels)
    assert f"{module}-" not in " ".join(wheels)  # the big package is in the halves, not among the small wheels
    r = sh(f"bash .device/{prefix}2/install.sh", repo, env)
    assert r.returncode == 3 and f".device/{prefix}1/stash.sh" in r.stderr  # without the first half, it says which call
    assert sh(f"bash .device/{prefix}1/stash.sh", repo, env).returncode == 0
    r = sh(f"bash .device/{prefix}2/install.sh", repo, env, PYTHONDONTWRITEBYTECODE="1")  # as the device's image may
    assert r.returncode == 0, r.stderr
    assert f"{module} {version} ready" in r.stdout
    site = Path(env["DEVICE_TMP"]) / "site"
    assert (site / module / "tests").exists() != repacked  # repacking drops the package's tests
    assert (site / "pydantic").is_dir() and not (site / "numpy").exists()
    # compiled at install: a python3 that writes no .pyc itself would compile every import again in every process
    assert list((site / module / "__pycache__").glob("__init__.*.pyc")), sorted(p.name for p in (site / module).iterdir())


def test_unknown_options_are_refused_with_the_usage(scratch):
    repo, env = scratch
    r = sh("bash benchmarks/device-wheels.sh --rays", repo, env)
    assert r.returncode == 2 and "--package ray" in r.stderr


def test_the_halves_are_cut_so_that_both_calls_carry_about_the_same(scratch):
    repo, env = scratch
    r = sh("bash benchmarks/device-wheels.sh --package ray fastapi", repo, env, FAKE_BIG_BYTES=str(200_000))
    assert r.returncode == 0, r.stderr
    one, two = repo / ".device" / "ray1", repo / ".device" / "ray2"
    first = (one / "part00").stat().st_size
    second = (two / "part01").stat().st_size + sum(w.stat().st_size for w in (two / "wheels").iterdir())
    assert first > (two / "part01").stat().st_size and abs(first - second) <= 1


def test_a_package_too_big_for_two_calls_travels_in_more_stashed_parts(scratch):
    """Where half of the package and the wheels exceed what one call may carry, the parts before the last are stashed
    one call each (P1, P1b, …); the install refuses an incomplete stash, naming the calls in order."""
    repo, env = scratch
    r = sh("bash benchmarks/device-wheels.sh --package ray fastapi", repo, env, FAKE_BIG_BYTES=str(5 * 1024 * 1024), HALF_MAX_MIB="2")
    assert r.returncode == 0, r.stderr
    dev = repo / ".device"
    stashes = sorted(p.name for p in dev.iterdir() if p.name.startswith("ray1"))
    assert stashes == ["ray1", "ray1b"]  # 5 MiB in three calls of at most 2 MiB each
    for name in stashes:
        assert (dev / name / "part00").stat().st_size <= 2 * 1024 * 1024
    last = (dev / "ray2" / "part01").stat().st_size + sum(w.stat().st_size for w in (dev / "ray2" / "wheels").iterdir())
    assert last <= 2 * 1024 * 1024
    assert sh("bash .device/ray1/stash.sh", repo, env).returncode == 0
    r = sh("bash .device/ray2/install.sh", repo, env)
    assert r.returncode == 3 and ".device/ray1b/stash.sh" in r.stderr  # one part stashed of several: refused, with the order
    for name in stashes[1:]:
        assert sh(f"bash .device/{name}/stash.sh", repo, env).returncode == 0
    r = sh("bash .device/ray2/install.sh", repo, env)
    assert r.returncode == 0, r.stderr
    assert "ray 2.60.0 ready" in r.stdout
