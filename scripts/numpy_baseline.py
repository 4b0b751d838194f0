#!/usr/bin/env python3
"""Vectorised NumPy implementations of MODEL.md, for comparison with `permap bench`.

Run as a script, it times ln Ψ on a workload shaped like permap's standard one (10 targets, 10
occluders, 2 lights, 50 previous poses, paper parameters) and prints the factor evaluations per
second (candidates × targets × factors / s):

    python3 scripts/numpy_baseline.py [N_CANDIDATES]

Imported, `log_psi_of_scene` and `metric_utility` compute ln Ψ and the metric utility of 2D
candidates for any 2D scene given as the dict of `permap.Scene.to_dict()` (paper profile);
scripts/python_bench.py times the utility against the package on `permap bench`'s own workload.
"""
import sys
import time

import numpy as np


def parabola(q, v, u, w, delta):
    """ln f of parabolas (vertices v, unit axes u, widths w: arrays of F) at points q (N×2) -> N×F."""
    d = q[:, None, :] - v[None, :, :]
    a = np.einsum("nfi,fi->nf", d, u)
    c2 = np.maximum(np.einsum("nfi,nfi->nf", d, d) - a * a, 0.0)
    inside = c2 / (w * w)[None, :] < a
    safe_a = np.where(inside, a, 1.0)
    return np.where(inside, np.log1p(delta * np.exp(-c2 / safe_a)), 0.0)


def log_psi_of_scene(scene, q):
    """ln Ψ_k at 2D points q (N×2) for every target of `scene` (a permap scene dict, paper
    profile): N×T."""
    f = scene["factors"]
    if f.get("profile", "paper") != "paper":
        raise ValueError("only the paper profile is implemented here")
    targets = scene["targets"]
    out = np.zeros((q.shape[0], len(targets)))
    red = np.zeros(q.shape[0])
    if f["redundancy"]["enabled"] and scene["previous_poses"]:
        poses = np.array([p["position"] for p in scene["previous_poses"]])
        dq = q[:, None, :] - poses[None, :, :]
        s = f["redundancy"]["sigma"]
        red = np.log1p(f["redundancy"]["delta"] * np.exp(-np.einsum("npi,npi->np", dq, dq) / (2 * s * s))).sum(axis=1)
    for k, t in enumerate(targets):
        tp = np.array(t["position"])
        if f["occlusion"]["enabled"] and scene["occluders"]:
            occ = np.array([o["position"] for o in scene["occluders"]])
            radii = np.array([o["radius"] for o in scene["occluders"]])
            axes = occ - tp
            axes /= np.linalg.norm(axes, axis=1)[:, None]
            width = f["occlusion"]["width"]
            w = np.full(len(occ), width) if width is not None else 2 * (t["radius"] + radii)
            out[:, k] += parabola(q, occ, axes, w, f["occlusion"]["delta"]).sum(axis=1)
        if f["light"]["enabled"] and scene["lights"]:
            axes = []
            for light in scene["lights"]:
                u = tp - np.array(light["position"]) if light.get("position") is not None else np.array(light["direction"])
                axes.append(u / np.linalg.norm(u))
            n = len(axes)
            out[:, k] += parabola(q, np.tile(tp, (n, 1)), np.array(axes), np.full(n, f["light"]["width"]), f["light"]["delta"]).sum(axis=1)
        out[:, k] += red
    return out


def metric_utility(scene, cands):
    """The metric utility (MODEL.md) of 2D candidates (N×3: x, y, heading): the sum over the targets
    in range and field of view of ½ ln det(I + P·J/Ψ), J = Hᵀ diag(1/σ_d², 1/σ_b²) H."""
    sensor = scene["sensor"]
    q, heading = cands[:, :2], cands[:, 2]
    wr, wb = 1 / sensor["sigma_range"] ** 2, 1 / sensor["sigma_bearing"] ** 2
    half_fov = np.radians(sensor["fov_deg"]) / 2
    log_psi = log_psi_of_scene(scene, q)
    total = np.zeros(len(cands))
    for k, t in enumerate(scene["targets"]):
        d = np.array(t["position"]) - q
        r2 = (d * d).sum(axis=1)
        r = np.sqrt(r2)
        bearing = np.angle(np.exp(1j * (np.arctan2(d[:, 1], d[:, 0]) - heading)))
        visible = (r > 1e-9) & (r <= sensor["range"]) & (np.abs(bearing) <= half_fov)
        (p00, p01), (p10, p11) = t["covariance"]
        safe_r = np.where(visible, r, 1.0)
        h0x, h0y = d[:, 0] / safe_r, d[:, 1] / safe_r
        h1x, h1y = -d[:, 1] / safe_r**2, d[:, 0] / safe_r**2
        # tr(P J) with J = wr h0 h0ᵀ + wb h1 h1ᵀ, and det J = wr wb det(H)² = wr wb / r².
        quad = lambda x, y: p00 * x * x + (p01 + p10) * x * y + p11 * y * y  # noqa: E731
        tr_pj = wr * quad(h0x, h0y) + wb * quad(h1x, h1y)
        psi = np.exp(log_psi[:, k])
        det = (p00 * p11 - p01 * p10) * wr * wb / safe_r**2
        total += np.where(visible, 0.5 * np.log1p(tr_pj / psi + det / psi**2), 0.0)
    return total


def main():
    rng = np.random.default_rng(2024)
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 100_000
    targets = rng.uniform(0.5, 9.5, (10, 2))
    t_radius = rng.uniform(0.1, 0.3, 10)
    occluders = rng.uniform(0.5, 9.5, (10, 2))
    o_radius = rng.uniform(0.2, 0.5, 10)
    light_point = rng.uniform(0.5, 9.5, 2)
    light_dir = np.array([0.6, -0.8])
    poses = rng.uniform(0.5, 9.5, (50, 2))
    cands = rng.uniform(0.0, 10.0, (n, 2))
    scene = {
        "targets": [{"position": list(t), "radius": r} for t, r in zip(targets, t_radius)],
        "occluders": [{"position": list(o), "radius": r} for o, r in zip(occluders, o_radius)],
        "lights": [{"position": list(light_point)}, {"direction": list(light_dir)}],
        "previous_poses": [{"position": list(p)} for p in poses],
        "factors": {
            "occlusion": {"enabled": True, "delta": 3.0, "width": None},
            "light": {"enabled": True, "delta": 2.0, "width": 3.0},
            "redundancy": {"enabled": True, "delta": 3.0, "sigma": 0.1},
        },
    }
    log_psi_of_scene(scene, cands[:1000])
    times = []
    for _ in range(5):
        start = time.perf_counter()
        log_psi_of_scene(scene, cands)
        times.append(time.perf_counter() - start)
    median = sorted(times)[2]
    evals = n * len(targets) * (len(occluders) + 2 + len(poses))
    print(f"numpy {np.__version__}: {n} candidates in {median * 1e3:.1f} ms (median of 5): {evals / median:.3e} factor evals/s")


if __name__ == "__main__":
    main()
