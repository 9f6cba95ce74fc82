"""Movie of a run: the bodies of every (strided) frame, grains shaded by speed.

GIF through matplotlib's PillowWriter (Pillow ships with matplotlib); MP4 through matplotlib's
ffmpeg writer, only when ``ffmpeg`` is on PATH (else InputError). Written to a temporary name with
the right extension, then renamed into place.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
from matplotlib.colors import Normalize

from drumsim.errors import InputError
from drumsim.io.atomic import atomic_write_bytes

from .plots import _figure, draw_bodies, snapshot

__all__ = ["write_movie"]


def write_movie(run, analysis, path, fmt="gif", max_frames=300, fps=20, dpi=80) -> Path:
    """Write the movie of an open RunData to ``path`` (.gif or .mp4); at most ``max_frames`` frames
    evenly strided over the run, ``fps`` frames per second. Returns the path."""
    from matplotlib import animation

    path = Path(path)
    if fmt == "gif":
        writer = animation.PillowWriter(fps=fps)
    elif fmt == "mp4":
        if shutil.which("ffmpeg") is None:
            raise InputError("movie: mp4 needs ffmpeg on PATH (not found); use gif instead")
        writer = animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
    else:
        raise InputError(f"movie: {fmt!r} is not a movie format (use gif or mp4)")
    T = run.n_frames
    if T == 0:
        raise InputError(f"{run.trajectory_path}: no frames to make a movie of")
    frames = np.unique(np.linspace(0, T - 1, min(T, max_frames)).round().astype(int))

    first = snapshot(run, int(frames[0]), analysis)
    # one colour scale for the whole movie, from the grain speeds over the run
    gv = analysis.grain_vel
    vs = np.hypot(gv[..., 0], gv[..., 1]).ravel() if gv.size else np.ones(1)
    vs = vs[np.isfinite(vs)]
    vmax = float(np.percentile(vs, 99.5)) if vs.size else 1.0
    vmax = vmax if vmax > 0 else 1.0
    norm = Normalize(0.0, vmax)
    fig = _figure(5.6, 5.6, layout=None)  # fixed layout: every frame the same size
    ax = fig.add_subplot()
    coll = draw_bodies(ax, first, norm)
    fig.colorbar(coll[0], ax=ax, label="grain speed |v| (cm/s)")
    title = ax.set_title("")

    # matplotlib's writers pick the format from the file name, so the frames go to a scratch file
    # with the movie's suffix, and its bytes then to ``path`` through the one atomic write
    try:
        with tempfile.TemporaryDirectory(prefix="drumsim-movie-") as scratch_dir:
            scratch = Path(scratch_dir) / f"movie{path.suffix}"
            with writer.saving(fig, str(scratch), dpi):
                for k in frames:
                    snap = snapshot(run, int(k), analysis)
                    g, w = ~snap.tri_wall, snap.tri_wall
                    coll[0].set_verts(snap.tri_vertices[g])
                    coll[0].set_array(snap.tri_speed[g])
                    coll[1].set_verts(snap.tri_vertices[w])
                    if snap.disk_center.size:
                        # patch collections cannot move their patches: redraw the disks
                        for c in coll[2:]:
                            c.remove()
                        coll = coll[:2] + draw_bodies_disks(ax, snap, norm)
                    where = f"stage {snap.stage}" if snap.stage >= 0 else "relaxation"
                    title.set_text(f"t = {snap.time:.2f} s, Ω = {snap.omega:.3g} 1/s, {where}")
                    writer.grab_frame()
            atomic_write_bytes(path, scratch.read_bytes())
    except (OSError, RuntimeError) as exc:
        raise InputError(f"{path}: cannot write the movie ({' '.join(str(exc).split())})") from None
    return path


def draw_bodies_disks(ax, snap, norm, cmap="viridis"):
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    dg = ~snap.disk_wall
    disk_g = PatchCollection([Circle(c, r) for c, r in zip(snap.disk_center[dg], snap.disk_radius[dg])],
                             array=snap.disk_speed[dg], cmap=cmap, norm=norm, edgecolors="none")
    disk_w = PatchCollection([Circle(c, r) for c, r in zip(snap.disk_center[~dg], snap.disk_radius[~dg])],
                             facecolors="0.6", edgecolors="0.4", linewidths=0.2)
    ax.add_collection(disk_w)
    ax.add_collection(disk_g)
    return (disk_g, disk_w)
