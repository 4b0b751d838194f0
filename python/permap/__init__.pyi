"""Type stubs of the permap package (the extension module permap._permap)."""

import os
from typing import Any, Literal, Optional, Sequence, Tuple, Union, overload

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike
Backend = Literal["auto", "gpu", "cpu", "reference"]
TaskName = Literal["metric", "semantic"]
Float64Array = npt.NDArray[np.float64]

class SceneError(ValueError):
    """A scene (or its map) that is malformed or inconsistent; the message names the source and the field."""

class GpuError(RuntimeError):
    """A failure on the GPU (a wgpu error, a lost device, a request the device cannot hold)."""

class NoAdapterError(GpuError):
    """backend="gpu" with no GPU adapter."""

class NumericalError(ArithmeticError):
    """A numerical failure in an estimator; the state is left as it was."""

class InternalError(RuntimeError):
    """A bug in permap (a Rust panic, caught before it reached Python)."""

class Scene:
    """A validated scene (SCENE.md): targets, occluders, lights, previous poses, factors, sensor, map."""

    @staticmethod
    def load(path: Union[str, os.PathLike[str]]) -> Scene:
        """Reads and validates a scene file (JSON)."""
    @staticmethod
    def from_json(text: str, source: str = "<scene>") -> Scene:
        """Parses and validates a scene from JSON text; ``source`` names it in errors."""
    @staticmethod
    def from_dict(d: dict[str, Any]) -> Scene:
        """Validates a scene given as a dict with the JSON's structure (errors name ``<dict>``)."""
    def to_json(self) -> str:
        """The scene as JSON text (every default spelt out)."""
    def to_dict(self) -> dict[str, Any]:
        """The scene as a dict; ``Scene.from_dict`` reads it back."""
    @property
    def dims(self) -> int:
        """2 or 3."""
    @property
    def n_targets(self) -> int:
        """The number of targets."""
    @property
    def bounds(self) -> Tuple[Tuple[float, ...], Tuple[float, ...]]:
        """``(min, max)``, each ``dims`` numbers."""
    @property
    def has_map(self) -> bool:
        """Whether the scene has a map."""

class Evaluator:
    """Computes perceptual maps and utilities on one path, keeping its device and buffers across calls."""

    def __init__(self, backend: Backend = "auto") -> None: ...
    @property
    def backend(self) -> Literal["gpu", "cpu", "reference"]:
        """The path in use."""
    @property
    def requested(self) -> Backend:
        """The backend asked for."""
    @property
    def fallbacks(self) -> list[str]:
        """Under "auto": the GPU failures recovered from on the fast CPU path."""
    def describe(self) -> str:
        """What runs, as the CLI prints it."""
    def set_memory_limit(self, limit: Optional[int]) -> None:
        """Limits the memory one request may take (bytes; None: what the machine has)."""
    def log_psi(self, scene: Scene, candidates: ArrayLike) -> Float64Array:
        """ln Psi of every (candidate, target) pair: shape (N, T)."""
    def psi(self, scene: Scene, candidates: ArrayLike) -> Float64Array:
        """Psi of every (candidate, target) pair: shape (N, T)."""
    def utility(self, scene: Scene, candidates: ArrayLike, task: TaskName = "metric") -> Float64Array:
        """The utility of every candidate: shape (N,)."""
    def best(self, scene: Scene, candidates: ArrayLike, task: TaskName = "metric") -> Tuple[int, float]:
        """The candidate with the largest utility (ties: the lowest index) as (index, utility)."""
    def log_psi_grid(
        self,
        scene: Scene,
        resolution: Optional[int] = None,
        target: Optional[int] = None,
        reduce: Optional[Literal["min", "max", "mean"]] = None,
    ) -> Float64Array:
        """ln Psi on a grid over the bounds: (ny, nx) in 2D, (nz, ny, nx) in 3D (as permap map --log --values)."""

class Ekf:
    """The metric task's EKF with the measurement covariance inflated by Psi."""

    def __init__(
        self, mean: ArrayLike, covariance: ArrayLike, sigma_range: float = 0.3, sigma_bearing: float = 0.1, update: str = "ekf"
    ) -> None:
        """update: "ekf" (the paper's filter), "iekf" (iterated EKF) or "ukf" (unscented update)."""
    @staticmethod
    def from_target(scene: Scene, target: int, update: str = "ekf") -> Ekf:
        """The EKF of a scene's target (its position and covariance as the prior, the scene's sensor)."""
    @property
    def update_kind(self) -> str:
        """"ekf", "iekf" or "ukf"."""
    @property
    def dims(self) -> int: ...
    @property
    def mean(self) -> Float64Array:
        """Shape (d,)."""
    @property
    def covariance(self) -> Float64Array:
        """Shape (d, d)."""
    def predict(self, pose: ArrayLike) -> Float64Array:
        """The measurement the estimate predicts from a pose: [range, azimuth(, elevation)]."""
    def update(self, z: ArrayLike, pose: ArrayLike, psi: float = 1.0) -> None:
        """Fuses measurement z taken from pose with noise R * psi, by the update chosen at construction."""

class CategoricalFusion:
    """The semantic task's class belief, fused with detections tempered by alpha = 1/Psi."""

    def __init__(self, belief: ArrayLike) -> None: ...
    @staticmethod
    def from_target(scene: Scene, target: int) -> CategoricalFusion:
        """The fusion of a scene's target's class_probs."""
    @property
    def belief(self) -> Float64Array:
        """Shape (C,)."""
    @property
    def entropy(self) -> float:
        """Shannon entropy in nats."""
    def update(self, z: ArrayLike, pose: Optional[ArrayLike] = None, psi: float = 1.0) -> None:
        """Fuses detector probabilities z (shape (C,)) with weight 1/psi."""

class ExperimentPart:
    """The runs of a range of an experiment's environments (picklable); see permap.merge."""

    @property
    def env_range(self) -> Tuple[int, int]: ...
    @property
    def config(self) -> dict[str, Any]: ...
    def to_json(self) -> str: ...

def plan(
    scene: Scene,
    pose: ArrayLike,
    samples: int = 100,
    radius: float = 2.0,
    seed: int = 0,
    task: TaskName = "metric",
    backend: Backend = "auto",
    evaluator: Optional[Evaluator] = None,
    clearance: float = 0.0,
) -> dict[str, Any]:
    """The next best view from pose, as permap plan chooses it: the content of best.json.

    With a map, candidates lie in free cells with `clearance` metres of free space around them."""

def sample_candidates(scene: Scene, pose: ArrayLike, n: int, radius: float = 2.0, seed: int = 0) -> Float64Array:
    """The n candidates permap.plan draws around pose: (n, 3) in 2D, (n, 5) in 3D."""

def standard_workload(n: int, dims: int = 2, seed: int = 2024) -> Tuple[Scene, Float64Array]:
    """The seeded workload of permap bench: its scene and n candidates."""

@overload
def experiment(
    task: Literal["metric", "semantic", "all"] = "all",
    envs: int = 50,
    steps: int = 50,
    seed: int = 0,
    methods: Optional[Sequence[str]] = None,
    candidates: int = 100,
    backend: Backend = "auto",
    out: Optional[Union[str, os.PathLike[str]]] = None,
    plots: bool = True,
    env_range: None = None,
) -> dict[str, Any]: ...
@overload
def experiment(
    task: Literal["metric", "semantic", "all"] = "all",
    envs: int = 50,
    steps: int = 50,
    seed: int = 0,
    methods: Optional[Sequence[str]] = None,
    candidates: int = 100,
    backend: Backend = "auto",
    out: None = None,
    plots: bool = True,
    *,
    env_range: Union[Tuple[int, int], Sequence[int], range],
) -> ExperimentPart: ...
def merge(parts: Sequence[ExperimentPart], out: Optional[Union[str, os.PathLike[str]]] = None) -> dict[str, Any]:
    """Joins parts covering every environment once into the summary of one run."""

def adapters() -> list[dict[str, Any]]:
    """The GPU adapters wgpu sees."""

def read_log(path: Union[str, os.PathLike[str]]) -> list[dict[str, Any]]:
    """A measurement log (docs/design/LOG.md): its measurements in file order, each with ``scene``
    replaced by the scene dict it names; a bad line raises SceneError naming the line and field."""
