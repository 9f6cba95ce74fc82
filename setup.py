"""The two pieces of the build that pyproject.toml cannot say: the shipped scenarios and the commit.

``configs/`` (the scenarios the Makefile, the docs and the tests use) is the one source of truth. A
wheel carries a copy of it as ``drumsim/data/configs`` (``drumsim configs``, ``drumsim run paper``
after ``pip install``), made here at build time; a checkout reads ``configs/`` directly
(drumsim.config.configs_dir).

An installed drumsim is not a git checkout, so ``run.json`` could not say which commit made a run:
the build stamps it into the package as ``drumsim/_build_info.json`` (``commit``, ``dirty``: tracked
files differed from it, ``built_utc``), read by drumsim.provenance.git_state. An sdist carries the
stamp of the checkout it was made from, so a wheel built from it has it too. An editable install
reads git itself. Everything else is in pyproject.toml.
"""

import datetime
import json
import shutil
import subprocess
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.command.sdist import sdist

HERE = Path(__file__).resolve().parent
BUILD_INFO = "_build_info.json"


def build_info():
    """The commit of the checkout being built (and whether tracked files differ from it), or the
    stamp an sdist carries; None when neither is there."""
    try:
        commit = subprocess.run(["git", "-C", str(HERE), "rev-parse", "HEAD"], capture_output=True,
                                text=True, timeout=10, check=False)
        status = subprocess.run(["git", "-C", str(HERE), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=10, check=False)
        if commit.returncode == 0 and status.returncode == 0 and (HERE / ".git").exists():
            return {"commit": commit.stdout.strip(), "dirty": bool(status.stdout.strip()),
                    "built_utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")}
    except (OSError, subprocess.SubprocessError):
        pass
    stamped = HERE / "drumsim" / BUILD_INFO          # an unpacked sdist
    if stamped.is_file():
        try:
            return json.loads(stamped.read_text(encoding="utf-8"))
        except ValueError:
            return None
    return None


def write_build_info(package_dir: Path) -> None:
    info = build_info()
    if info is not None:
        (package_dir / BUILD_INFO).write_text(json.dumps(info, indent=1) + "\n", encoding="utf-8")


class BuildPyWithConfigs(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):      # an editable install reads configs/ and git in place
            return
        write_build_info(Path(self.build_lib) / "drumsim")
        dest = Path(self.build_lib) / "drumsim" / "data" / "configs"
        if dest.exists():
            shutil.rmtree(dest)
        for src in sorted((HERE / "configs").rglob("*.toml")):
            target = dest / src.relative_to(HERE / "configs")
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, target)


class SdistWithBuildInfo(sdist):
    def make_release_tree(self, base_dir, files):
        super().make_release_tree(base_dir, files)
        write_build_info(Path(base_dir) / "drumsim")


setup(cmdclass={"build_py": BuildPyWithConfigs, "sdist": SdistWithBuildInfo})
