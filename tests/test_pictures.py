"""The browser tests' screenshots go to an ignored folder, so a test run leaves the tree clean; the README's
pictures in docs/images/ are rewritten only by `make pictures`, which runs the same browser tests."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import browser_support
import pytest

ROOT = Path(__file__).resolve().parents[1]


class FakePage:
    def screenshot(self, path: str) -> None:
        Path(path).write_bytes(b"\x89PNG not a real picture")


def test_a_test_run_leaves_the_readme_pictures_alone(tmp_path, monkeypatch):
    monkeypatch.delenv(browser_support.DOCS_IMAGES_VAR, raising=False)
    monkeypatch.setattr(browser_support, "ARTIFACTS", tmp_path / "artifacts")
    docs = ROOT / "docs" / "images"
    before = {p.name: p.read_bytes() for p in docs.iterdir()}
    path = browser_support.docs_screenshot(FakePage(), "dashboard")
    assert path == tmp_path / "artifacts" / "dashboard.png" and path.exists()
    assert {p.name: p.read_bytes() for p in docs.iterdir()} == before


def test_make_pictures_names_the_folder_the_pictures_go_to(tmp_path, monkeypatch):
    monkeypatch.setenv(browser_support.DOCS_IMAGES_VAR, str(tmp_path / "images"))
    monkeypatch.setattr(browser_support, "ARTIFACTS", tmp_path / "artifacts")
    path = browser_support.docs_screenshot(FakePage(), "dashboard")
    assert path == tmp_path / "images" / "dashboard.png" and path.read_bytes().startswith(b"\x89PNG")


def test_the_screenshot_folder_is_ignored_by_git():
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    rel = browser_support.ARTIFACTS.relative_to(ROOT) / "any.png"
    assert subprocess.run(["git", "check-ignore", "-q", str(rel)], cwd=ROOT).returncode == 0, f"{rel} is not ignored"


def test_make_pictures_takes_every_picture_the_readme_shows():
    """Each docs/images/NAME.png in the README is a docs_screenshot(…, "NAME") of a test file `make pictures` runs, or
    a picture `benchmarks.pictures render` writes (which the recipe runs on a GPU run's data)."""
    makefile = (ROOT / "Makefile").read_text()
    recipe = re.search(r"^pictures:.*\n((?:\t.*\n)+)", makefile, re.M)
    assert recipe, "no `pictures` target"
    assert "DFSPH_DOCS_IMAGES=" in recipe.group(1) and "docs/images" in recipe.group(1)
    files = re.findall(r"tests/\S+\.py", recipe.group(1))
    taken = {name for f in files for name in re.findall(r'docs_screenshot\(\w+, "(\w+)"\)', (ROOT / f).read_text())}
    if "benchmarks.pictures render" in recipe.group(1):
        taken |= set(re.findall(r'images / "(\w+)\.png"', (ROOT / "benchmarks" / "pictures.py").read_text()))
    taken |= set(re.findall(r"docs/images/(\w+)\.png", recipe.group(1)))  # a picture the recipe writes itself (a CPU run's plot)
    shown = set(re.findall(r"\]\(docs/images/(\w+)\.png\)", (ROOT / "README.md").read_text()))
    assert shown and shown <= taken, (shown, taken)
