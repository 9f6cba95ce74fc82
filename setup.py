"""The one piece of the build that pyproject.toml cannot say: the shipped scenarios.

``configs/`` (the scenarios the Makefile, the docs and the tests use) is the one source of truth. A
wheel carries a copy of it as ``drumsim/data/configs`` (``drumsim configs``, ``drumsim run paper``
after ``pip install``), made here at build time; a checkout reads ``configs/`` directly
(drumsim.config.configs_dir). Everything else is in pyproject.toml.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent


class BuildPyWithConfigs(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):      # an editable install reads configs/ in place
            return
        dest = Path(self.build_lib) / "drumsim" / "data" / "configs"
        if dest.exists():
            shutil.rmtree(dest)
        for src in sorted((HERE / "configs").rglob("*.toml")):
            target = dest / src.relative_to(HERE / "configs")
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, target)


setup(cmdclass={"build_py": BuildPyWithConfigs})
