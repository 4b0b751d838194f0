"""Type stubs of the permap package (the extension module permap._permap)."""

import os
from typing import Any, List, Literal, Mapping, Optional, Sequence, Tuple, TypedDict, Union, overload

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike
Backend = Literal["auto", "gpu", "cpu", "reference"]
TaskName = Literal["metric", "semantic"]
WorldName = Literal["circles", "maps"]
Float64Array = npt.NDArray[np.float64]

# The dicts the package returns. A class `_X` holds the keys always present and `X(_X,
# total=False)` adds those present only sometimes (2D or 3D, metric or semantic, a map, ...).

# Scenes (SCENE.md), as Scene.to_dict() writes them (every default spelt out).

class SceneBounds(TypedDict):
    min: List[float]
    max: List[float]

class _SceneTarget(TypedDict):
    position: List[float]
    radius: float
    covariance: List[List[float]]

class SceneTarget(_SceneTarget, total=False):
    class_probs: List[float]

class SceneDisc(TypedDict):
    position: List[float]
    radius: float

class SceneLight(TypedDict, total=False):
    """A point light (``position``) or a directional one (``direction``)."""

    position: List[float]
    direction: List[float]

class _ScenePose(TypedDict):
    position: List[float]

class ScenePose(_ScenePose, total=False):
    """2D: ``heading``; 3D: ``yaw`` and ``pitch``."""

    heading: float
    yaw: float
    pitch: float

class OcclusionFactor(TypedDict):
    enabled: bool
    delta: float
    width: Optional[float]

class LightFactor(TypedDict):
    enabled: bool
    delta: float
    width: float

class RedundancyFactor(TypedDict):
    enabled: bool
    delta: float
    sigma: float

class _SceneVisibility(TypedDict):
    delta: float

class SceneVisibility(_SceneVisibility, total=False):
    enabled: bool
    rays: int

class _SceneFactors(TypedDict):
    occlusion: OcclusionFactor
    light: LightFactor
    redundancy: RedundancyFactor
    visibility: SceneVisibility
    profile: Literal["paper", "smooth"]

class SceneFactors(_SceneFactors, total=False):
    psi_power: int

class SceneSensor(TypedDict):
    range: float
    min_range: float
    fov_deg: float
    vfov_deg: float
    sigma_range: float
    sigma_bearing: float
    confidence_near: float
    confidence_far: float

class SceneMap(TypedDict, total=False):
    """One of ``occupancy``, ``voxels``, ``points`` or ``octomap`` (a file), and its settings (MAPS.md)."""

    occupancy: str
    voxels: str
    points: str
    octomap: str
    occupied_thresh: float
    origin: List[float]
    resolution: float
    unknown: Literal["occupied", "free"]

class Occupancy(TypedDict):
    """``Scene.occupancy()``: ``cells`` (``uint8``, shape ``(nz, ny, nx)`` in 3D and ``(ny, nx)`` in
    2D, x fastest, row 0 at the smallest y; 0 free, 1 occupied, 255 unknown, as a ``.npy`` voxel map
    reads them), ``origin`` (the min corner of cell 0, ``dims`` numbers), ``resolution`` (metres per
    cell) and ``unknown`` (how unknown cells count)."""

    cells: npt.NDArray[np.uint8]
    origin: List[float]
    resolution: float
    unknown: Literal["occupied", "free"]

class _SceneDict(TypedDict):
    dims: int
    bounds: SceneBounds
    targets: List[SceneTarget]
    occluders: List[SceneDisc]
    lights: List[SceneLight]
    previous_poses: List[ScenePose]
    factors: SceneFactors
    sensor: SceneSensor

class SceneDict(_SceneDict, total=False):
    map: SceneMap

# permap.plan: the content of best.json.

class _BestView(TypedDict):
    index: int
    position: List[float]
    utility: float
    gains: List[float]
    path: List[List[float]]
    path_length: float

class BestView(_BestView, total=False):
    """2D: ``heading``; 3D: ``yaw`` and ``pitch``."""

    heading: float
    yaw: float
    pitch: float

class _PlannedView(_BestView):
    reward: float

class PlannedView(_PlannedView, total=False):
    """A view of a planned sequence: 2D ``heading``; 3D ``yaw`` and ``pitch``."""

    heading: float
    yaw: float
    pitch: float

class _HorizonSearch(TypedDict):
    planner: Literal["greedy", "mcts"]
    horizon: int
    discount: float
    travel_cost: float

class HorizonSearch(_HorizonSearch, total=False):
    """``iterations``, ``exploration``, ``rollout`` and ``seed``: the mcts planner's."""

    iterations: int
    exploration: float
    rollout: Literal["greedy", "random"]
    seed: int

class _PlanResult(TypedDict):
    best: Union[PlannedView, BestView]
    candidates: int
    task: TaskName
    backend: str

class PlanResult(_PlanResult, total=False):
    """``horizon`` above 1: ``best`` is the first view of ``sequence`` (a PlannedView), with the
    search's ``value`` (its discounted return), settings and counts."""

    sequence: List[PlannedView]
    value: float
    search: HorizonSearch
    views_evaluated: int
    requests: int
    nodes: int

# permap.experiment and permap.merge: the content of summary.json.

class MetricMethodSummary(TypedDict):
    final_nees: Optional[float]
    final_rmse: Optional[float]
    targets_seen: float
    path_length: float
    occlusion_hits: int
    light_hits: int

class SemanticMethodSummary(TypedDict):
    final_confidence: Optional[float]
    final_accuracy: Optional[float]
    targets_seen: float
    path_length: float
    occlusion_hits: int
    light_hits: int

class MetricSummary(TypedDict, total=False):
    """One entry per method that ran, and the 95% interval of the average NEES."""

    Basic: MetricMethodSummary
    Occlusions: MetricMethodSummary
    Light: MetricMethodSummary
    PreviousPoses: MetricMethodSummary
    Visibility: MetricMethodSummary
    Complete: MetricMethodSummary
    CompleteVisibility: MetricMethodSummary
    Calibrated: MetricMethodSummary
    nees_interval: List[float]

class SemanticSummary(TypedDict, total=False):
    """One entry per method that ran."""

    Basic: SemanticMethodSummary
    Occlusions: SemanticMethodSummary
    Light: SemanticMethodSummary
    PreviousPoses: SemanticMethodSummary
    Visibility: SemanticMethodSummary
    Complete: SemanticMethodSummary
    CompleteVisibility: SemanticMethodSummary
    Calibrated: SemanticMethodSummary

class _WorldSettings(TypedDict):
    size: float
    targets: int
    lights: int
    classes: int
    target_radius: float
    clearance: float
    border_margin: float
    confusing_half_width: float

class WorldSettings(_WorldSettings, total=False):
    """``occluders`` and ``occluder_radius``: the circle worlds only."""

    occluders: int
    occluder_radius: List[float]

class TruthSettings(TypedDict):
    sigma_range: float
    sigma_bearing: float
    occlusion_gain: float
    light_increment: float
    backlight_half_angle: float
    gamma_max: float
    miss_max: float
    confidence_near: float
    confidence_far: float
    noise_near: float
    noise_far: float
    outlier_base: float
    outlier_per_gamma: float

class ExperimentSensor(TypedDict):
    range: float
    min_range: float
    fov_deg: float
    sigma_range: float
    sigma_bearing: float
    confidence_near: float
    confidence_far: float

class _ExperimentFactors(TypedDict):
    delta_o: float
    delta_l: float
    w_l: float
    delta_p: float
    sigma_p: float
    occlusion_width: str

class ExperimentFactors(_ExperimentFactors, total=False):
    """``delta_v``, ``visibility_rays`` and ``occluders``: the floor-plan worlds only."""

    delta_v: float
    visibility_rays: int
    occluders: str

class FloorPlanSettings(TypedDict):
    resolution: float
    wall_thickness: float
    min_room: float
    max_room: float
    door_width: float
    door_margin: float
    furniture_per_room: List[int]
    furniture_size: List[float]
    passage: float
    target_clearance: float
    robot_clearance: float
    disc_pitch: float

class _CalibrationSettings(TypedDict):
    train_envs: int
    training_seed: int
    gathered_by: str
    metric_objective: str
    semantic_objective: str

class CalibrationSettings(_CalibrationSettings, total=False):
    """The factors given for a task (rather than fitted), under its name."""

    metric: FactorsBlock
    semantic: FactorsBlock

class _ExperimentConfig(TypedDict):
    task: Literal["metric", "semantic", "all"]
    envs: int
    steps: int
    seed: int
    methods: List[str]
    candidates: int
    budget: float
    prior_sigma: float
    world: WorldSettings
    truth: TruthSettings
    sensor: ExperimentSensor
    factors: ExperimentFactors
    planner: str
    world_kind: WorldName
    estimator: Literal["ekf", "iekf", "ukf"]

class ExperimentConfig(_ExperimentConfig, total=False):
    """``calibration``: when the Calibrated method runs; ``floorplan``: the floor-plan worlds;
    ``horizon_planner``: a horizon above 1."""

    calibration: CalibrationSettings
    floorplan: FloorPlanSettings
    horizon_planner: HorizonSearch

class _ExperimentSummary(TypedDict):
    config: ExperimentConfig

class ExperimentSummary(_ExperimentSummary, total=False):
    """``metric`` and ``semantic``: the tasks that ran."""

    metric: MetricSummary
    semantic: SemanticSummary

# permap.calibrate: the content of the JSON that permap calibrate writes.

class FactorsBlock(TypedDict):
    """A scene's ``factors`` block (SCENE.md), as a fit writes it (no fit the package runs enables
    the visibility factor, so none has a ``visibility`` member)."""

    occlusion: OcclusionFactor
    light: LightFactor
    redundancy: RedundancyFactor
    profile: Literal["paper", "smooth"]
    psi_power: int

class FittedParameter(TypedDict):
    value: float
    interval: List[float]
    interval_at_bound: List[bool]

FittedParameters = TypedDict(
    "FittedParameters",
    {
        "occlusion.delta": FittedParameter,
        "light.delta": FittedParameter,
        "light.width": FittedParameter,
        "redundancy.delta": FittedParameter,
        "redundancy.sigma": FittedParameter,
    },
)

LikelihoodByPsiPower = TypedDict("LikelihoodByPsiPower", {"1": Optional[float], "2": Optional[float]})

class FitMeasurements(TypedDict):
    train: int
    held_out: int

class LikelihoodChange(TypedDict):
    before: float
    after: float

class _HeldOutCheck(TypedDict):
    log_likelihood_before: float
    log_likelihood_after: float

class HeldOutCheck(_HeldOutCheck, total=False):
    """The average NIS keys: the metric task only."""

    average_nis_before: float
    average_nis_after: float
    average_nis_interval: List[float]

class EvaluatorAgreement(TypedDict):
    log_likelihood: List[float]
    worst_rel_error: Optional[float]
    beyond_tolerance: int

class EvaluatorCheck(TypedDict):
    path: str
    measurements: int
    scenes: int
    at_start: EvaluatorAgreement
    at_fit: EvaluatorAgreement
    seconds_reduced: float
    seconds_evaluator: float

class _FitReport(TypedDict):
    objective: str
    level: float
    parameters: FittedParameters
    psi_power: int
    log_likelihood_by_psi_power: LikelihoodByPsiPower
    measurements: FitMeasurements
    log_likelihood: LikelihoodChange
    held_out: HeldOutCheck

class FitReport(_FitReport, total=False):
    """``evaluator``: unless calibrate(backend=None)."""

    evaluator: EvaluatorCheck

class CalibrateResult(TypedDict):
    task: TaskName
    factors: FactorsBlock
    fit: FitReport

# permap.read_log: the measurements of a log (LOG.md), each with its scene.

class _LogView(TypedDict):
    position: List[float]

class LogView(_LogView, total=False):
    """2D: ``heading``; 3D: ``yaw`` and ``pitch``."""

    heading: float
    yaw: float
    pitch: float

class MetricEstimate(TypedDict):
    position: List[float]
    covariance: List[List[float]]

class _RangeBearing(TypedDict):
    range: float
    bearing: float

class RangeBearing(_RangeBearing, total=False):
    """``elevation``: 3D only."""

    elevation: float

class ClassProbs(TypedDict):
    class_probs: List[float]

class PositionTruth(TypedDict):
    position: List[float]

ClassTruth = TypedDict("ClassTruth", {"class": int})

class _LogMeasurementBase(TypedDict):
    kind: Literal["measurement"]
    scene: SceneDict
    run: str
    step: int
    target: int
    view: LogView

class _MetricLogMeasurement(_LogMeasurementBase):
    task: Literal["metric"]
    estimate: MetricEstimate
    z: RangeBearing

class MetricLogMeasurement(_MetricLogMeasurement, total=False):
    """``truth``: when the log has the ground truth."""

    truth: PositionTruth

class _SemanticLogMeasurement(_LogMeasurementBase):
    task: Literal["semantic"]
    estimate: ClassProbs
    z: ClassProbs

class SemanticLogMeasurement(_SemanticLogMeasurement, total=False):
    """``truth``: when the log has the ground truth."""

    truth: ClassTruth

LogMeasurement = Union[MetricLogMeasurement, SemanticLogMeasurement]

# permap.adapters: the GPU adapters, as permap info lists them.

class AdapterInfo(TypedDict):
    name: str
    backend: str
    device_type: str
    driver: str
    max_storage_buffer_binding_size: int
    max_buffer_size: int

class SceneError(ValueError):
    """A scene (or its map) that is malformed or inconsistent; the message names the source and the field."""

class LogError(ValueError):
    """A measurement log (LOG.md) that is malformed, or a scene line in it; the message names the log, the line and the field."""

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
    def from_dict(d: Mapping[str, Any]) -> Scene:
        """Validates a scene given as a dict with the JSON's structure (errors name ``<dict>``)."""
    def to_json(self) -> str:
        """The scene as JSON text (every default spelt out)."""
    def to_dict(self) -> SceneDict:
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
    def occupancy(self) -> Optional[Occupancy]:
        """The map's cells and geometry, for every kind of map (``None`` without a map)."""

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
        self, mean: ArrayLike, covariance: ArrayLike, sigma_range: float = 0.3, sigma_bearing: float = 0.1, update: str = "iekf"
    ) -> None:
        """update: "iekf" (iterated EKF, the default, as permap experiment's), "ekf" (the paper's filter) or "ukf" (unscented update)."""
    @staticmethod
    def from_target(scene: Scene, target: int, update: str = "iekf") -> Ekf:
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
    def config(self) -> ExperimentConfig: ...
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
    horizon: int = 1,
    planner: Literal["greedy", "mcts"] = "greedy",
    discount: float = 0.9,
    travel_cost: float = 0.05,
    iterations: int = 200,
    exploration: float = 1.0,
    rollout: Literal["greedy", "random"] = "greedy",
) -> PlanResult:
    """The next best view from pose, as permap plan chooses it: the content of best.json.

    best["path"] is the path from the pose to the view (the pose first, metres) and
    best["path_length"] its length. With a map, candidates are the views reachable along a
    collision-free path of at most `radius` metres through free cells with `clearance` metres of
    free space around them.
    With horizon above 1, the planned sequence of that many views (`sequence`, each with its
    gains and path; `best` is its first view), searched by `planner`."""

def sample_candidates(scene: Scene, pose: ArrayLike, n: int, radius: float = 2.0, seed: int = 0) -> Float64Array:
    """The n candidates permap.plan draws around pose (with a map: reachable within radius along
    free cells): (n, 3) in 2D, (n, 5) in 3D."""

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
    world: WorldName = "circles",
    horizon: int = 1,
    planner: Literal["greedy", "mcts"] = "greedy",
    discount: float = 0.9,
    travel_cost: float = 0.05,
    iterations: int = 200,
    exploration: float = 1.0,
    rollout: Literal["greedy", "random"] = "greedy",
) -> ExperimentSummary: ...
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
    world: WorldName = "circles",
    horizon: int = 1,
    planner: Literal["greedy", "mcts"] = "greedy",
    discount: float = 0.9,
    travel_cost: float = 0.05,
    iterations: int = 200,
    exploration: float = 1.0,
    rollout: Literal["greedy", "random"] = "greedy",
) -> ExperimentPart: ...
def merge(parts: Sequence[ExperimentPart], out: Optional[Union[str, os.PathLike[str]]] = None) -> ExperimentSummary:
    """Joins parts covering every environment once into the summary of one run."""

def adapters() -> List[AdapterInfo]:
    """The GPU adapters wgpu sees."""

def read_log(path: Union[str, os.PathLike[str]]) -> List[LogMeasurement]:
    """A measurement log (docs/design/LOG.md): its measurements in file order, each with ``scene``
    replaced by the scene dict it names; a bad line raises LogError naming the file, the line and the field."""

def calibrate(
    task: TaskName,
    log: Optional[Union[str, os.PathLike[str]]] = None,
    *,
    log_text: Optional[str] = None,
    envs: Optional[int] = None,
    steps: Optional[int] = None,
    world: Optional[WorldName] = None,
    seed: int = 0,
    no_truth: bool = False,
    objective: Literal["auto", "errors", "innovations", "filter", "truth", "next"] = "auto",
    psi_power: Optional[Union[Literal["auto", "1", "2"], Literal[1, 2]]] = None,
    level: float = 0.95,
    held_out: float = 0.2,
    backend: Optional[Literal["auto", "gpu", "cpu", "reference", "none"]] = "auto",
    estimator: Literal["ekf", "iekf", "ukf"] = "iekf",
) -> CalibrateResult:
    """The fit of permap calibrate: the factors' parameters fitted to the log ``log`` (a file),
    ``log_text`` (its content) or, with neither, to one simulated from ``envs`` (20) training
    environments of ``steps`` (50) steps in ``world`` ("circles"). ``psi_power`` None: "auto";
    ``backend`` None: no evaluator check; ``estimator``: the update the simulated runs fuse with
    and "filter" replays. A bad log raises LogError."""
