"""Test helper: a synthetic run directory in the layout of docs/RUNDIR.md, with known answers.

The bed is a square lattice of square grains (4 triangle bodies each) filling a circular segment of
the drum whose flat surface is inclined by θ(Ω) = θ_c + a·Ω². The lattice is aligned with the
surface and symmetric about the surface normal through the centre, so the COM angle and the
surface line are exactly θ. Grains within ``flow_rows`` rows of the surface move downhill at
v_s(Ω); the rest turn rigidly with the drum. Observables are built so that σ_flow of each stage is
exactly the requested value. Nothing of drumsim is imported: this writes the contract directly.
"""

from __future__ import annotations

import math
from pathlib import Path

import h5py
import numpy as np

DT = 2e-5  # s, the integration step used for the step counters


def segment_lattice(theta, radius, spacing, offset=0.0, aligned=True, phase=(0.0, 0.5)):
    """Lattice points (grain centres) filling {|r| ≤ radius, r·n ≤ offset}, n = (sin θ, cos θ).

    ``aligned``: the lattice axes follow the surface (t, n); points at s = (i + phase[0])·spacing
    along t and h = offset − (j + phase[1])·spacing along n, so the top row lies on a line parallel
    to the surface, half a spacing below it (phase (0, 0.5) makes the set mirror-symmetric about
    the normal through the centre). Otherwise an axis-aligned lattice x = i·a, y = j·a + a/2 cut by
    the same segment. Returns ``[G, 2]`` cm relative to the drum centre.
    """
    a = spacing
    n_max = int(math.ceil(2 * radius / a)) + 2
    i = np.arange(-n_max, n_max + 1)
    if aligned:
        S, J = np.meshgrid((i + phase[0]) * a, np.arange(0, 2 * n_max + 2), indexing="ij")
        H = offset - (J + phase[1]) * a
        S, H = S.ravel(), H.ravel()
        keep = S * S + H * H <= radius * radius
        S, H = S[keep], H[keep]
        t = np.array([math.cos(theta), -math.sin(theta)])
        n = np.array([math.sin(theta), math.cos(theta)])
        return S[:, None] * t + H[:, None] * n
    X, Y = np.meshgrid(i * a, i * a + 0.5 * a, indexing="ij")
    P = np.column_stack([X.ravel(), Y.ravel()])
    n = np.array([math.sin(theta), math.cos(theta)])
    keep = (np.hypot(P[:, 0], P[:, 1]) <= radius) & (P @ n <= offset)
    return P[keep]


def square_bodies(side):
    """Body-frame vertices [4, 3, 2] and centroids [4, 2] (grain frame) of the 4 triangles of a
    square of ``side`` cut by its diagonals, counter-clockwise."""
    h = side / 2
    corners = np.array([[h, -h], [h, h], [-h, h], [-h, -h]])
    tris, cents = [], []
    for k in range(4):
        tri = np.array([[0.0, 0.0], corners[k], corners[(k + 1) % 4]])
        c = tri.mean(axis=0)
        tris.append(tri - c)
        cents.append(c)
    return np.array(tris), np.array(cents)


def rot(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


DEFAULT_SIGMA = {("up", 0.2): 0.5, ("up", 0.6): 0.15, ("up", 1.0): 0.04,
                 ("down", 0.6): 0.06, ("down", 0.2): 0.4}


def write_synthetic_run(run_dir, *, radius=2.0, side=0.15, wall_thickness=0.15,
                        omegas_up=(0.2, 0.6, 1.0), omegas_down=(0.6, 0.2), theta_c=25.0, a=4.0,
                        sigma=None, v_surf=lambda w: 2.0 + 3.0 * w, flow_rows=5,
                        stage_time=2.0, relax_time=0.5, sample_interval=0.01,
                        frame_interval=0.1, keep_last=1.0, virtual=False, write_com=True,
                        theta_com_convention="positive", seed=0, n_wall=48):
    """Write ``run_dir/{config.toml, trajectory.h5}``; return the truth as a dict.

    ``keep_last`` < 1 cuts the data of the last stage to that fraction (a stopped run).
    ``virtual``: frames and observables in two segment files behind virtual datasets, as during a
    run. ``theta_com_convention``: "positive" writes theta_com as drumsim defines it,
    atan2(−x_com, −y_com) (positive for the pile on the left); "architecture" its negative (an old
    spelling). ``write_com``: also write the com observable.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    sigma = dict(DEFAULT_SIGMA if sigma is None else sigma)
    theta_of = lambda w: theta_c + a * w * w  # noqa: E731 (deg)

    stages = [("up", w) for w in omegas_up] + [("down", w) for w in omegas_down]
    n_relax = int(round(relax_time / sample_interval))
    n_stage = int(round(stage_time / sample_interval))
    fstride = int(round(frame_interval / sample_interval))
    S = n_relax + n_stage * len(stages)
    if keep_last < 1.0:
        S = n_relax + n_stage * (len(stages) - 1) + int(round(keep_last * n_stage))
    j = np.arange(S)
    t = j * sample_interval
    step = np.rint(t / DT).astype(np.int64)
    stage = np.full(S, -1, dtype=np.int64)
    stage[n_relax:] = (j[n_relax:] - n_relax) // n_stage
    omega = np.where(stage < 0, stages[0][1], np.array([w for _, w in stages])[np.maximum(stage, 0)])
    branch = np.where(stage < 0, 0, np.array([1 if b == "up" else -1 for b, _ in stages])[np.maximum(stage, 0)])
    theta_deg = theta_of(omega)

    # --- the bed: lattice configuration at θ = 0, rotated by −θ per sample -------------------------
    r_lat = radius - wall_thickness - side * math.sqrt(0.5)
    q0 = segment_lattice(0.0, r_lat, side)  # horizontal surface at y = 0
    G = q0.shape[0]
    tri_v, tri_c = square_bodies(side)
    density = 10.0  # g/cm²
    m_tri = density * side * side / 4
    surface_h = q0[:, 1].max()
    in_flow = q0[:, 1] >= surface_h - (flow_rows - 0.5) * side
    com0 = q0.mean(axis=0)
    d_com = float(np.hypot(*com0))

    # --- observables ------------------------------------------------------------------------
    theta_noise = np.zeros(S)
    flow_pos = np.zeros(S)
    flow_neg = np.zeros(S)
    truth_stages = []
    for k, (b, w) in enumerate(stages):
        idx = np.flatnonzero(stage == k)
        if idx.size == 0:
            continue
        # mean backflow = what rigid rotation carries (MassBalance): Ω·Σ_{y<0} m|y|
        qk = q0 @ rot(-math.radians(theta_of(w))).T
        mu = w * 4 * m_tri * float(np.sum(np.clip(-qk[:, 1], 0.0, None)))
        x = rng.exponential(size=idx.size)
        z = (x - x.mean()) / x.std()  # exactly mean 0, std 1 over the stage
        s = sigma[(b, w)]
        flow_pos[idx] = mu * (1.0 + s * z)
        flow_neg[idx] = mu
        e = rng.normal(size=idx.size)
        theta_noise[idx] = 0.3 * (e - e.mean())  # zero mean: the stage mean of θ is exact
        complete = k < len(stages) - 1 or keep_last >= 1.0
        truth_stages.append(dict(index=k, branch=b, omega=w, theta_deg=theta_of(w), sigma_flow=s,
                                 v_surf=v_surf(w), complete=complete, flow_mean=mu))
    rel = stage < 0
    flow_pos[rel] = 0.5 * (1 + rng.random(rel.sum()))
    flow_neg[rel] = 0.5
    th_s = np.radians(theta_deg + theta_noise)
    com = np.column_stack([-d_com * np.sin(th_s), -d_com * np.cos(th_s)])
    theta_arch = np.arctan2(com[:, 0], -com[:, 1])
    drum_angle = np.cumsum(omega) * sample_interval

    obs = {
        "omega": omega.astype(float), "drum_angle": drum_angle, "stage": stage, "branch": branch,
        "flow_pos": flow_pos, "flow_neg": flow_neg,
        "theta_com": theta_arch if theta_com_convention == "architecture" else -theta_arch,
        "kinetic_energy": 0.1 * flow_pos, "beam_energy": np.full(S, 1e-3),
        "n_contacts": np.full(S, 4 * G, dtype=np.int64),
        "max_overlap": 0.02 + 0.01 * rng.random(S), "mean_overlap": np.full(S, 0.005),
        "n_fallback": np.zeros(S, dtype=np.int64), "wall_torque": np.ones(S),
    }
    if write_com:
        obs["com"] = com

    # --- frames ----------------------------------------------------------------------------
    fidx = np.arange(0, S, fstride)
    T = fidx.size
    Nw = n_wall
    N = 4 * G + Nw
    position = np.zeros((T, N, 2))
    angle = np.zeros((T, N))
    velocity = np.zeros((T, N, 2))
    angvel = np.zeros((T, N))
    wall_ang0 = np.linspace(0, 2 * np.pi, Nw, endpoint=False)
    wall_v = np.array([[0.0, 0.0], [0.06, 0.05], [-0.06, 0.05]])
    wall_v = wall_v - wall_v.mean(axis=0)
    for f, jj in enumerate(fidx):
        th = math.radians(theta_deg[jj])  # the bed follows the stage's θ (no noise)
        Rm = rot(-th)
        q = q0 @ Rm.T
        tvec = np.array([math.cos(th), -math.sin(th)])
        vg = omega[jj] * np.column_stack([q[:, 1], -q[:, 0]])  # rigid clockwise rotation
        vg[in_flow] = v_surf(omega[jj]) * tvec
        for k in range(4):
            position[f, k:4 * G:4] = q + (Rm @ tri_c[k])
            velocity[f, k:4 * G:4] = vg
        angle[f, :4 * G] = -th
        phase = drum_angle[jj]
        ang = wall_ang0 - phase
        rw = (radius - 0.05) * np.column_stack([np.cos(ang), np.sin(ang)])
        position[f, 4 * G:] = rw
        angle[f, 4 * G:] = ang
        velocity[f, 4 * G:] = omega[jj] * np.column_stack([rw[:, 1], -rw[:, 0]])
        angvel[f, 4 * G:] = -omega[jj]
    vertices = np.zeros((N, 3, 2))
    for k in range(4):
        vertices[k:4 * G:4] = tri_v[k]
    vertices[4 * G:] = wall_v
    mass = np.r_[np.full(4 * G, m_tri), np.full(Nw, 0.05)]
    inertia = np.r_[np.full(4 * G, m_tri * side * side / 18), np.full(Nw, 1e-4)]
    grain = np.r_[np.repeat(np.arange(G), 4), np.full(Nw, -1)]
    species = np.r_[np.zeros(4 * G, dtype=np.int64), np.where(np.arange(Nw) % 2 == 0, 3, 2)]
    bradius = np.r_[np.full(4 * G, np.max(np.hypot(tri_v[..., 0], tri_v[..., 1]))),
                    np.full(Nw, 0.08)]

    config = f"""seed = {seed}

[drum]
diameter = {2 * radius}
wall_elements = {Nw // 2}
wall_size = {wall_thickness}

[grains]
shape = "squares"
fill = 0.5
size_min = {side}
size_max = {side}
density = {density}

[schedule]
omega_min = {min(omegas_up)}
omega_max = {max(omegas_up)}
omega_step = 0.4
relax_time = {relax_time}
stage_time = {stage_time}
branches = "up-down"

[time]
dt = {DT}

[output]
frame_interval = {frame_interval}
sample_interval = {sample_interval}
"""
    (run_dir / "config.toml").write_text(config)

    frames = {"position": position, "angle": angle, "velocity": velocity,
              "angular_velocity": angvel}
    units = {"position": "cm", "angle": "rad", "velocity": "cm s-1", "angular_velocity": "s-1"}
    ft, fs = t[fidx], step[fidx]
    path = run_dir / "trajectory.h5"
    if not virtual:
        with h5py.File(path, "w") as h:
            _header(h, mass, inertia, grain, species, vertices, bradius, config, radius)
            for name, val in frames.items():
                g = h.create_group(f"particles/bodies/{name}")
                g.create_dataset("step", data=fs)
                g.create_dataset("time", data=ft)
                g.create_dataset("value", data=val).attrs["unit"] = units[name]
            for name, val in obs.items():
                g = h.create_group(f"observables/{name}")
                g.create_dataset("step", data=step)
                g.create_dataset("time", data=t)
                g.create_dataset("value", data=val)
    else:
        seg_dir = run_dir / "segments"
        seg_dir.mkdir(exist_ok=True)
        cut_f, cut_s = T // 2, fidx[T // 2]
        pieces = [(0, cut_f, 0, cut_s), (cut_f, T, cut_s, S)]
        seg_names = []
        for n, (f0, f1, s0, s1) in enumerate(pieces):
            name = f"segments/seg-{n:04d}.h5"
            seg_names.append(name)
            with h5py.File(run_dir / name, "w") as h:
                for key, val in frames.items():
                    h[f"{key}/step"] = fs[f0:f1]
                    h[f"{key}/time"] = ft[f0:f1]
                    h[f"{key}/value"] = val[f0:f1]
                for key, val in obs.items():
                    h[f"obs/{key}/step"] = step[s0:s1]
                    h[f"obs/{key}/time"] = t[s0:s1]
                    h[f"obs/{key}/value"] = val[s0:s1]
        with h5py.File(path, "w") as h:
            _header(h, mass, inertia, grain, species, vertices, bradius, config, radius)

            def vds(target, src, arrays, ranges):
                for sub, arr in arrays.items():
                    layout = h5py.VirtualLayout(shape=arr.shape, dtype=arr.dtype)
                    for name, (a0, a1) in zip(seg_names, ranges):
                        shape = (a1 - a0,) + arr.shape[1:]
                        layout[a0:a1] = h5py.VirtualSource(name, f"{src}/{sub}", shape=shape)
                    h.create_virtual_dataset(f"{target}/{sub}", layout)

            for key, val in frames.items():
                vds(f"particles/bodies/{key}", key, {"step": fs, "time": ft, "value": val},
                    [(p[0], p[1]) for p in pieces])
            for key, val in obs.items():
                vds(f"observables/{key}", f"obs/{key}", {"step": step, "time": t, "value": val},
                    [(p[2], p[3]) for p in pieces])

    return dict(stages=truth_stages, theta_c=theta_c, a=a, n_grains=G, radius=radius,
                side=side, omega_cr_up=1.0, omega_cr_down=0.6, d_com=d_com,
                n_frames=T, n_samples=S, n_bodies=N)


def _header(h, mass, inertia, grain, species, vertices, bradius, config, radius):
    g = h.create_group("h5md")
    g.attrs["version"] = np.array([1, 1])
    g.create_group("author").attrs["name"] = "synthetic"
    c = g.create_group("creator")
    c.attrs["name"] = "tests/synthetic_run.py"
    c.attrs["version"] = "0"
    pb = h.create_group("particles/bodies")
    box = pb.create_group("box")
    box.attrs["dimension"] = 2
    box.attrs["boundary"] = np.array([b"none", b"none"])
    pb["mass"] = mass
    pb["inertia"] = inertia
    pb["grain"] = grain
    pb["species"] = species
    pb["shape/vertices"] = vertices
    pb["shape/radius"] = bradius
    h["parameters/config"] = config
    d = h.create_group("parameters/drum")
    d.attrs["center"] = np.zeros(2)
    d.attrs["radius"] = radius
