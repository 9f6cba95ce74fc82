"""Packaging (issue 12, item 5): the sdist carries what the tests, the docs and the Makefile need; a
wheel built from that sdist alone ships the scenarios of configs/, and an installed drumsim lists and
resolves them; the version has one source.

Builds with setuptools' PEP 517 backend (what ``pip install dist/drumsim-*.tar.gz`` and
``python -m build --no-isolation`` call) in a copy of the checkout under tmp, so the checkout gets no
egg-info or build/ directory. About 10–20 s; ``-m 'not packaging'`` skips it.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

from conftest import CONFIGS, ROOT

pytestmark = pytest.mark.packaging

# the checkout's own state and outputs, never part of a source distribution
IGNORE = shutil.ignore_patterns(".git", ".venv", "runs", "results", "build", "dist", "*.egg-info",
                                "__pycache__", "*.pyc", ".pytest_cache", ".ruff_cache")


def _backend(project: Path, hook: str, out: Path) -> str:
    code = f"import sys; from setuptools import build_meta; print(build_meta.{hook}(sys.argv[1]))"
    r = subprocess.run([sys.executable, "-c", code, str(out)], cwd=project, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout.strip().splitlines()[-1]


def _can_build_wheels() -> bool:
    """setuptools >= 70.1 has bdist_wheel itself (the test extra asks for it); older ones need `wheel`."""
    import importlib.util

    import setuptools
    major, minor = (int(x) for x in setuptools.__version__.split(".")[:2])
    return (major, minor) >= (70, 1) or importlib.util.find_spec("wheel") is not None


@pytest.fixture(scope="module")
def sdist_build(tmp_path_factory):
    """(sdist path, member names relative to its top directory, the unpacked sdist's directory)."""
    tmp = tmp_path_factory.mktemp("pkg")
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=IGNORE, symlinks=True)
    sdist = tmp / "dist" / _backend(src, "build_sdist", tmp / "dist")
    with tarfile.open(sdist) as tf:
        names = tf.getnames()
        tf.extractall(tmp / "unpacked")
    members = {n.split("/", 1)[1] for n in names if "/" in n}
    return sdist, members, tmp / "unpacked" / names[0].split("/")[0]


@pytest.fixture(scope="module")
def built(sdist_build):
    """(sdist path, members, wheel path): the wheel built from the unpacked sdist alone, as pip
    builds one from dist/drumsim-*.tar.gz."""
    sdist, members, unpacked = sdist_build
    if not _can_build_wheels():
        pytest.skip("this setuptools cannot build wheels: pip install 'setuptools>=70.1' (the test extra)")
    return sdist, members, unpacked.parent.parent / "dist" / _backend(unpacked, "build_wheel",
                                                                         unpacked.parent.parent / "dist")


def _tracked(*paths) -> set[str]:
    r = subprocess.run(["git", "ls-files", "--", *paths], cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:           # not a git checkout (an unpacked sdist): the files on disk
        return {p.relative_to(ROOT).as_posix() for d in paths for p in (ROOT / d).rglob("*") if p.is_file()
                and "__pycache__" not in p.parts}
    return set(r.stdout.split())


def test_sdist_carries_configs_docs_tests_scripts_and_make(sdist_build):
    sdist, members, _ = sdist_build
    from drumsim import __version__
    assert sdist.name == f"drumsim-{__version__}.tar.gz"
    for f in ("LICENSE", "CITATION.cff", "README.md", "Makefile", "pyproject.toml", "setup.py", "MANIFEST.in",
              "drumsim/__init__.py", "drumsim/cli.py", "tests/conftest.py", "configs/paper.toml",
              "configs/sweeps/smoke.toml", "docs/CONFIG.md", "docs/PERFORMANCE.md"):
        assert f in members, f
    # every tracked file of these trees, figures included
    for tree in ("configs", "docs", "tests", "scripts", "mk", "drumsim"):
        missing = {f for f in _tracked(tree) if f.endswith((".py", ".toml", ".md", ".png", ".mk", ".csv", ".json"))}
        missing -= members
        assert not missing, (tree, sorted(missing)[:10])
    assert any(m.startswith("docs/figures/") and m.endswith(".png") for m in members)
    assert not [m for m in members if "__pycache__" in m or m.endswith(".pyc") or m.startswith(("runs/", "results/"))]


def test_tests_import_only_what_the_sdist_carries(sdist_build):
    """Every local module a test imports (conftest, synthetic_run, scripts) is in the sdist."""
    _, members, _ = sdist_build
    local = {p.stem for p in (ROOT / "tests").glob("*.py")} | {p.stem for p in (ROOT / "scripts").glob("*.py")}
    for t in (ROOT / "tests").glob("*.py"):
        for mod in re.findall(r"^\s*(?:from|import) (\w+)", t.read_text(encoding="utf-8"), re.M):
            if mod in local:
                assert f"tests/{mod}.py" in members or f"scripts/{mod}.py" in members, (t.name, mod)


def test_the_shipped_tests_run_from_the_unpacked_sdist(sdist_build):
    """README "Running the tests of a release": unpack the sdist, run pytest there (a few of the
    tests here; they use the unpacked configs/ and docs/, not this checkout's)."""
    _, _, unpacked = sdist_build
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/test_configs.py",
                        "-k", "checkout_reads or first_sentence_of_its_comment or config_reference_is_up_to_date"],
                       cwd=unpacked, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and "3 passed" in r.stdout, r.stdout[-3000:] + r.stderr[-2000:]


def test_wheel_ships_configs_and_an_installed_drumsim_finds_them(built, tmp_path):
    _, _, wheel = built
    with zipfile.ZipFile(wheel) as zf:
        shipped = {n.split("drumsim/data/configs/", 1)[1] for n in zf.namelist() if "drumsim/data/configs/" in n}
        meta = zf.read(next(n for n in zf.namelist() if n.endswith(".dist-info/METADATA"))).decode()
    assert shipped == {p.relative_to(CONFIGS).as_posix() for p in CONFIGS.rglob("*.toml")}
    from drumsim import __version__
    assert f"\nVersion: {__version__}\n" in meta and "BSD" in meta
    assert "Requires-Dist: ruff" in meta and "Requires-Dist: pytest" in meta
    # install it (no dependencies: they are this interpreter's) and ask it from outside the checkout
    target = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-index",
                        "--target", str(target), str(wheel)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    env = {**os.environ, "PYTHONPATH": str(target)}
    work = tmp_path / "work"
    work.mkdir()

    def drumsim(*args):
        return subprocess.run([sys.executable, "-m", "drumsim", *args], cwd=work, env=env, capture_output=True,
                              text=True, timeout=300)

    r = drumsim("configs")
    assert r.returncode == 0, r.stderr
    assert str(target / "drumsim" / "data" / "configs") in r.stdout
    assert re.search(r"^paper\s+The paper's protocol", r.stdout, re.M), r.stdout
    r = drumsim("config", "paper", "--set", "grains.fill=0.3")
    assert r.returncode == 0, r.stderr
    assert "fill = 0.3" in r.stdout and re.search(r"^dt = [0-9.e-]+$", r.stdout, re.M)
    r = drumsim("--version")
    assert r.returncode == 0 and __version__ in r.stdout, r.stderr


def test_the_version_has_one_source():
    """pyproject.toml reads drumsim.__version__; CITATION.cff must say the same version."""
    import tomllib

    from drumsim import __version__
    proj = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert "version" not in proj["project"] and "version" in proj["project"]["dynamic"]
    assert proj["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "drumsim.__version__"}
    cff = (ROOT / "CITATION.cff").read_text(encoding="utf-8")
    assert re.search(r"^version: (\S+)$", cff, re.M).group(1) == __version__
