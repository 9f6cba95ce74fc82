"""Run-directory writers (docs/RUNDIR.md): the H5MD trajectory and the checkpoint, both crash-safe."""

from drumsim.io.checkpoint import read_checkpoint, write_checkpoint
from drumsim.io.h5md import TrajectoryWriter

__all__ = ["TrajectoryWriter", "read_checkpoint", "write_checkpoint"]
