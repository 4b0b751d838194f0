"""permap: perceptual maps for robotic active perception, from NumPy.

Perceptual factors (occlusion, back-lighting, redundant nearby viewpoints) multiply into a map
Psi(q) >= 1 of a viewpoint q; it inflates the estimators' measurement noise and steers a
next-best-view planner. This package wraps the permap Rust library (the same code as the ``permap``
command line): results equal the CLI's to the bit on the same backend, and every long call releases
the GIL.

    import numpy as np, permap
    scene = permap.Scene.load("examples/scenes/teaser.json")
    ev = permap.Evaluator("cpu")
    cands = np.array([[1.0, 5.0, 0.0], [5.0, 1.0, 1.57]])     # (N, 3): x, y, heading
    ev.log_psi(scene, cands)                                    # (N, T) float64
    ev.utility(scene, cands, task="metric")                     # (N,) float64
    permap.plan(scene, pose=(3.8, 3.7, 0.8), backend="cpu")     # the content of best.json
    permap.calibrate("metric", "run.jsonl")                     # the fit of permap calibrate
"""

from ._permap import (
    CategoricalFusion,
    Ekf,
    Evaluator,
    ExperimentPart,
    GpuError,
    InternalError,
    LogError,
    NoAdapterError,
    NumericalError,
    Scene,
    SceneError,
    __version__,
    adapters,
    calibrate,
    experiment,
    merge,
    plan,
    read_log,
    sample_candidates,
    standard_workload,
)

__all__ = [
    "CategoricalFusion",
    "Ekf",
    "Evaluator",
    "ExperimentPart",
    "GpuError",
    "InternalError",
    "LogError",
    "NoAdapterError",
    "NumericalError",
    "Scene",
    "SceneError",
    "__version__",
    "adapters",
    "calibrate",
    "read_log",
    "experiment",
    "merge",
    "plan",
    "sample_candidates",
    "standard_workload",
]
