"""3D views of permap scenes as rerun recordings (``.rrd``), for ``pip install permap[viz]``.

A heatmap slice says little about a 3D scene; a rerun recording can be turned around in rerun's
viewer (``rerun scene.rrd``). This module logs, over the package's public API only:

- a scene (``log_scene``): its bounds, its map's occupied voxels (as boxes or points), its targets
  with their covariance ellipsoids, its lights, occluders and previous poses;
- ln Psi over a grid (``log_log_psi_grid``) or the utility over a plane (``log_utility``), as points
  coloured by value, the values kept beside them (``log_psi`` / ``utility``);
- a plan (``log_plan``: the pose and the next best view) or an experiment run (``log_run``: the
  views and estimates of a measurement log, one ``step`` of the timeline per measurement).

``record(scene, path, ...)`` does all of it into one file. Entity paths (what a reader of the
file finds): ``world/bounds``, ``world/map/occupied``, ``world/targets``, ``world/targets/covariance``,
``world/lights``, ``world/occluders``, ``world/previous_poses``, ``world/log_psi``, ``world/utility``,
``world/plan/pose``, ``world/plan/best``, ``world/run/views``, ``world/run/path``,
``world/run/estimates``. 2D scenes are drawn in the plane z = 0.

rerun is imported on first use, so ``import permap.viz`` works without it and the core package
never depends on it.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any, Iterable, Literal, Mapping, Optional, Sequence, Union

import numpy as np

import permap

if TYPE_CHECKING:
    import rerun as rr

__all__ = [
    "covariance_ellipsoid",
    "log_log_psi_grid",
    "log_map",
    "log_plan",
    "log_run",
    "log_scene",
    "log_utility",
    "new_recording",
    "record",
]

APPLICATION_ID = "permap"

# A perceptually ordered ramp (viridis' ends and three stops between), for values mapped to [0, 1].
_RAMP = np.array(
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]],
    dtype=np.float64,
)


def _rerun() -> Any:
    try:
        import rerun
    except ImportError as e:  # pragma: no cover - the message is the point
        raise ImportError("permap.viz needs rerun-sdk: pip install 'permap[viz]' (or pip install rerun-sdk)") from e
    return rerun


def new_recording(path: Union[str, os.PathLike[str]], recording_id: Optional[str] = None) -> "rr.RecordingStream":
    """A rerun recording stream writing to the file ``path`` (``.rrd``); ``recording_id`` fixes its id."""
    rr = _rerun()
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    rec.save(os.fspath(path))
    return rec


def _xyz(points: np.ndarray) -> np.ndarray:
    """Points of 2 or 3 components as 3D (z = 0 for 2D)."""
    p = np.asarray(points, dtype=np.float64)
    p = p.reshape(-1, p.shape[-1]) if p.size else p.reshape(0, p.shape[-1] if p.ndim else 3)
    if p.shape[1] == 2:
        p = np.hstack([p, np.zeros((len(p), 1))])
    return p


def colours(values: np.ndarray, lo: Optional[float] = None, hi: Optional[float] = None) -> np.ndarray:
    """RGB (``uint8``, ``(N, 3)``) of ``values`` on the ramp from ``lo`` (default: the finite minimum)
    to ``hi`` (the finite maximum); a non-finite value is grey."""
    v = np.asarray(values, dtype=np.float64).ravel()
    finite = np.isfinite(v)
    out = np.full((len(v), 3), 128, dtype=np.uint8)
    if not finite.any():
        return out
    lo = float(v[finite].min()) if lo is None else lo
    hi = float(v[finite].max()) if hi is None else hi
    t = np.clip((v[finite] - lo) / (hi - lo), 0.0, 1.0) if hi > lo else np.zeros(int(finite.sum()))
    x = t * (len(_RAMP) - 1)
    i = np.minimum(x.astype(np.int64), len(_RAMP) - 2)
    f = (x - i)[:, None]
    out[finite] = np.round(_RAMP[i] * (1 - f) + _RAMP[i + 1] * f).astype(np.uint8)
    return out


def _quaternion(r: np.ndarray) -> np.ndarray:
    """The unit quaternion (x, y, z, w) of a rotation matrix."""
    m = r
    t = np.trace(m)
    q: Any
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def covariance_ellipsoid(covariance: Any, sigmas: float = 1.0, flat: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """The half sizes and rotation (a quaternion x, y, z, w) of the ``sigmas``-sigma ellipsoid of a
    2x2 or 3x3 covariance; a 2D one gets ``flat`` metres of half height."""
    c = np.asarray(covariance, dtype=np.float64)
    if c.shape not in ((2, 2), (3, 3)):
        raise ValueError(f"covariance: shape {c.shape}; expected (2, 2) or (3, 3)")
    if c.shape == (2, 2):
        c3 = np.zeros((3, 3))
        c3[:2, :2] = c
        c3[2, 2] = (flat / sigmas) ** 2
        c = c3
    w, v = np.linalg.eigh(0.5 * (c + c.T))
    if np.linalg.det(v) < 0:
        v[:, 0] = -v[:, 0]
    return sigmas * np.sqrt(np.clip(w, 0.0, None)), _quaternion(v)


def _cells_to_keep(occ: Mapping[str, Any], max_voxels: int) -> tuple[np.ndarray, float]:
    """The centres of the occupied cells (3D) and their size, coarsened by whole factors of 2 (a
    coarse cell is occupied when any of its cells is) until at most ``max_voxels`` remain."""
    cells = np.asarray(occ["cells"])
    occupied = cells == 1
    if occupied.ndim == 2:
        occupied = occupied[None]
    res = float(occ["resolution"])
    origin = np.zeros(3)
    origin[: len(occ["origin"])] = occ["origin"]
    factor = 1
    while int(occupied.sum()) > max_voxels and max(occupied.shape) > 1:
        nz, ny, nx = (-(-s // 2) for s in occupied.shape)
        padded = np.zeros((nz * 2, ny * 2, nx * 2), dtype=bool)
        padded[: occupied.shape[0], : occupied.shape[1], : occupied.shape[2]] = occupied
        occupied = padded.reshape(nz, 2, ny, 2, nx, 2).any(axis=(1, 3, 5))
        factor *= 2
    k, j, i = np.nonzero(occupied)
    size = res * factor
    centres = origin + (np.stack([i, j, k], axis=1) + 0.5) * size
    if cells.ndim == 2:
        centres[:, 2] = 0.0
    return centres, size


def log_map(
    rec: "rr.RecordingStream",
    scene: permap.Scene,
    path: str = "world/map",
    as_points: bool = False,
    max_voxels: int = 200_000,
) -> int:
    """The scene's occupied cells under ``path/occupied``, as boxes (or points with ``as_points``),
    coarsened by factors of 2 to at most ``max_voxels``; returns how many were logged (0 without a
    map)."""
    rr = _rerun()
    occ = scene.occupancy()
    if occ is None:
        return 0
    centres, size = _cells_to_keep(occ, max_voxels)
    grey = np.full((len(centres), 3), 150, dtype=np.uint8)
    if as_points:
        rec.log(f"{path}/occupied", rr.Points3D(centres, radii=0.5 * size, colors=grey), static=True)
    else:
        half = np.full((len(centres), 3), 0.5 * size)
        if scene.dims == 2:
            half[:, 2] = 0.5 * float(occ["resolution"])
        rec.log(f"{path}/occupied", rr.Boxes3D(centers=centres, half_sizes=half, colors=grey, fill_mode="solid"), static=True)
    return len(centres)


def log_scene(
    rec: "rr.RecordingStream",
    scene: permap.Scene,
    path: str = "world",
    as_points: bool = False,
    max_voxels: int = 200_000,
    sigmas: float = 1.0,
) -> None:
    """The scene (static): bounds, map, targets with their ``sigmas``-sigma covariance ellipsoids,
    lights, occluders and previous poses."""
    rr = _rerun()
    d = scene.to_dict()
    lo, hi = _xyz(np.array(d["bounds"]["min"]))[0], _xyz(np.array(d["bounds"]["max"]))[0]
    rec.log(f"{path}/bounds", rr.Boxes3D(mins=[lo], sizes=[hi - lo]), static=True)
    log_map(rec, scene, f"{path}/map", as_points=as_points, max_voxels=max_voxels)
    targets = d["targets"]
    if targets:
        centres = _xyz(np.array([t["position"] for t in targets]))
        rec.log(
            f"{path}/targets",
            rr.Points3D(centres, radii=[t.get("radius", 0.1) for t in targets], labels=[f"target {k}" for k in range(len(targets))]),
            static=True,
        )
        _log_ellipsoids(rec, f"{path}/targets/covariance", centres, [t["covariance"] for t in targets], sigmas)
    if d["lights"]:
        rec.log(f"{path}/lights", rr.Points3D(_xyz(np.array([li["position"] for li in d["lights"]])), colors=[255, 220, 0]), static=True)
    if d["occluders"]:
        centres = _xyz(np.array([o["position"] for o in d["occluders"]]))
        radii = np.array([o["radius"] for o in d["occluders"]])
        half = np.stack([radii, radii, radii if scene.dims == 3 else np.full(len(radii), 0.01)], axis=1)
        rec.log(f"{path}/occluders", rr.Ellipsoids3D(centers=centres, half_sizes=half, colors=[200, 60, 60]), static=True)
    if d["previous_poses"]:
        rec.log(f"{path}/previous_poses", rr.Points3D(_xyz(np.array([p["position"] for p in d["previous_poses"]]))), static=True)


def _log_ellipsoids(rec: "rr.RecordingStream", path: str, centres: np.ndarray, covariances: Iterable[Any], sigmas: float) -> None:
    rr = _rerun()
    shapes = [covariance_ellipsoid(c, sigmas) for c in covariances]
    rec.log(
        path,
        rr.Ellipsoids3D(
            centers=centres,
            half_sizes=[h for h, _ in shapes],
            quaternions=[q for _, q in shapes],
            colors=[80, 160, 255],
        ),
        static=True,
    )


def _grid_centres(scene: permap.Scene, shape: Sequence[int]) -> np.ndarray:
    """The centres of the cells of a grid of ``shape`` (``(ny, nx)`` or ``(nz, ny, nx)``) over the
    scene's bounds, in the grid's memory order (x fastest)."""
    lo, hi = (np.asarray(b, dtype=np.float64) for b in scene.bounds)
    axes = [lo[a] + (np.arange(n) + 0.5) * (hi[a] - lo[a]) / n for a, n in enumerate(reversed(shape))]
    mesh = np.meshgrid(*reversed(axes), indexing="ij")
    return _xyz(np.stack([m.ravel() for m in reversed(mesh)], axis=1))


def _in_free_space(scene: permap.Scene, centres: np.ndarray) -> np.ndarray:
    """Which of ``centres`` lie in a free cell of the scene's map (all of them without a map)."""
    occ = scene.occupancy()
    if occ is None:
        return np.ones(len(centres), dtype=bool)
    cells = np.asarray(occ["cells"])
    cells3 = cells[None] if cells.ndim == 2 else cells
    origin = np.zeros(3)
    origin[: len(occ["origin"])] = occ["origin"]
    idx = np.floor((centres - origin) / float(occ["resolution"])).astype(np.int64)
    if cells.ndim == 2:
        idx[:, 2] = 0
    shape = np.array(cells3.shape[::-1])
    inside = np.all((idx >= 0) & (idx < shape), axis=1)
    free = np.zeros(len(centres), dtype=bool)
    i = idx[inside]
    free[inside] = cells3[i[:, 2], i[:, 1], i[:, 0]] == 0
    return free


def log_log_psi_grid(
    rec: "rr.RecordingStream",
    scene: permap.Scene,
    evaluator: permap.Evaluator,
    resolution: Optional[int] = None,
    target: Optional[int] = None,
    reduce: Optional[str] = "mean",
    path: str = "world/log_psi",
    free_only: bool = True,
) -> np.ndarray:
    """ln Psi over a grid of the bounds (``Evaluator.log_psi_grid``) as points coloured by value,
    the values beside them as ``log_psi``; with a map and ``free_only``, only cells whose centre is
    in free space. Returns the whole grid's values."""
    rr = _rerun()
    kwargs: dict[str, Any] = {"resolution": resolution}
    if target is not None:
        kwargs["target"] = target
    else:
        kwargs["reduce"] = reduce
    values = evaluator.log_psi_grid(scene, **kwargs)
    centres = _grid_centres(scene, values.shape)
    flat = values.ravel()
    keep = _in_free_space(scene, centres) if free_only else np.ones(len(flat), dtype=bool)
    rec.log(path, rr.Points3D(centres[keep], colors=colours(flat[keep])), rr.AnyValues(log_psi=flat[keep]), static=True)
    return values


def log_utility(
    rec: "rr.RecordingStream",
    scene: permap.Scene,
    evaluator: permap.Evaluator,
    resolution: int = 60,
    task: Literal["metric", "semantic"] = "metric",
    headings: int = 8,
    z: Optional[float] = None,
    path: str = "world/utility",
) -> np.ndarray:
    """The utility over a plane of the bounds (``resolution`` cells along the longer side; in 3D at
    height ``z``, default the targets' mean height), the best of ``headings`` headings per cell, as
    points coloured by value with the values as ``utility``. Only cells in free space (with a map)
    are evaluated. Returns the positions and the values, ``(N, 4)``: x, y, z, utility."""
    rr = _rerun()
    lo, hi = (np.asarray(b, dtype=np.float64) for b in scene.bounds)
    extent = hi[:2] - lo[:2]
    n = np.maximum(1, np.round(resolution * extent / extent.max())).astype(int)
    shape = (int(n[1]), int(n[0]))
    plane = _grid_centres(_Plane(lo[:2], hi[:2]), shape)  # type: ignore[arg-type]
    if scene.dims == 3:
        d = scene.to_dict()
        plane[:, 2] = float(np.mean([t["position"][2] for t in d["targets"]])) if z is None else z
    plane = plane[_in_free_space(scene, plane)]
    angles = np.arange(headings) * (2 * np.pi / headings)
    pos = np.repeat(plane, headings, axis=0)
    yaw = np.tile(angles, len(plane))[:, None]
    cands = np.hstack([pos[:, :2], yaw]) if scene.dims == 2 else np.hstack([pos, yaw, np.zeros_like(yaw)])
    u = evaluator.utility(scene, cands, task=task).reshape(len(plane), headings).max(axis=1) if len(plane) else np.zeros(0)
    rec.log(path, rr.Points3D(plane, colors=colours(u)), rr.AnyValues(utility=u), static=True)
    return np.hstack([plane, u[:, None]])


class _Plane:
    """Bounds of a plane, standing in for a scene in ``_grid_centres``."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray) -> None:
        self.bounds = (tuple(lo), tuple(hi))


def _view_arrow(view: Mapping[str, Any], length: float) -> tuple[np.ndarray, np.ndarray]:
    p = _xyz(np.array(view["position"]))[0]
    yaw = float(view.get("heading", view.get("yaw", 0.0)))
    pitch = float(view.get("pitch", 0.0))
    return p, length * np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])


def log_plan(rec: "rr.RecordingStream", pose: Sequence[float], plan: Mapping[str, Any], path: str = "world/plan", length: float = 0.5) -> None:
    """A plan (``permap.plan``'s result) from ``pose`` (x, y, heading in 2D; x, y, z, yaw, pitch in
    3D): both views as arrows ``length`` metres long, the best one labelled with its utility."""
    rr = _rerun()
    pose = list(pose)
    view = {"position": pose[:2], "heading": pose[2]} if len(pose) == 3 else {"position": pose[:3], "yaw": pose[3], "pitch": pose[4]}
    o, v = _view_arrow(view, length)
    rec.log(f"{path}/pose", rr.Arrows3D(origins=[o], vectors=[v], colors=[255, 255, 255]), static=True)
    best = plan["best"]
    o, v = _view_arrow(best, length)
    label = f"next best view, utility {best['utility']:.3g}"
    rec.log(f"{path}/best", rr.Arrows3D(origins=[o], vectors=[v], colors=[255, 80, 0], labels=[label]), static=True)


def log_run(
    rec: "rr.RecordingStream",
    measurements: Sequence[Mapping[str, Any]],
    run: Optional[str] = None,
    path: str = "world/run",
    sigmas: float = 1.0,
    length: float = 0.4,
) -> int:
    """One run of a measurement log (``permap.read_log``; ``run`` names it, default the first one):
    per measurement, on the timeline ``step``, the view (an arrow) and, for the metric task, the
    estimate's covariance ellipsoid; the path of the views so far. Returns the measurements logged."""
    rr = _rerun()
    if run is None:
        run = measurements[0]["run"] if measurements else None
    mine = [m for m in measurements if m["run"] == run]
    trail: list[np.ndarray] = []
    for m in mine:
        rec.set_time("step", sequence=int(m["step"]))
        o, v = _view_arrow(m["view"], length)
        trail.append(o)
        rec.log(f"{path}/views", rr.Arrows3D(origins=[o], vectors=[v]))
        rec.log(f"{path}/path", rr.LineStrips3D([np.array(trail)]))
        if m["task"] == "metric":
            est = m["estimate"]
            shape = covariance_ellipsoid(est["covariance"], sigmas)
            rec.log(
                f"{path}/estimates",
                rr.Ellipsoids3D(centers=_xyz(np.array(est["position"])), half_sizes=[shape[0]], quaternions=[shape[1]]),
                rr.AnyValues(target=[int(m["target"])]),
            )
    return len(mine)


def record(
    scene: permap.Scene,
    path: Union[str, os.PathLike[str]],
    evaluator: Optional[permap.Evaluator] = None,
    psi_resolution: Optional[int] = 40,
    utility_resolution: Optional[int] = None,
    pose: Optional[Sequence[float]] = None,
    plan: Optional[Mapping[str, Any]] = None,
    measurements: Optional[Sequence[Mapping[str, Any]]] = None,
    max_voxels: int = 200_000,
    recording_id: Optional[str] = None,
) -> None:
    """Writes a recording of ``scene`` to ``path``: the scene, ln Psi (mean over the targets) on a
    grid of ``psi_resolution`` cells along the longest side (``None``: not logged), the utility
    over a plane (``utility_resolution``; ``None``: not logged), a plan from ``pose`` (``plan``, or
    ``permap.plan`` from ``pose`` when ``plan`` is ``None``) and a run of ``measurements``."""
    ev = evaluator if evaluator is not None else permap.Evaluator("auto")
    rec = new_recording(path, recording_id)
    try:
        log_scene(rec, scene, max_voxels=max_voxels)
        if psi_resolution is not None:
            log_log_psi_grid(rec, scene, ev, resolution=psi_resolution)
        if utility_resolution is not None:
            log_utility(rec, scene, ev, resolution=utility_resolution)
        if pose is not None:
            result = plan if plan is not None else permap.plan(scene, pose, evaluator=ev)
            log_plan(rec, pose, result)
        if measurements:
            log_run(rec, measurements)
    finally:
        rec.flush()
        rec.disconnect()
