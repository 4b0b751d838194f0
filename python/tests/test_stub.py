"""The type stub (permap/__init__.pyi) against the package at runtime: every dict a function returns
has the keys its TypedDict declares (the optional ones may be missing) and no other, nested dicts
and lists included, with values of the declared types; and every key the stub declares is met in
some result, so that it declares nothing the package never returns."""
import __future__
import json
import os
import pathlib
import typing
from typing import Any, Dict, List, Literal, Tuple

import numpy as np
import pytest

import permap
from conftest import ROOT, scene_path

STUB = ROOT / "python" / "permap" / "__init__.pyi"


@pytest.fixture(scope="module")
def stub():
    """The stub's names, from executing it with its annotations left as text (then resolved)."""
    code = compile(STUB.read_text(), str(STUB), "exec", flags=__future__.annotations.compiler_flag, dont_inherit=True)
    names = {"__name__": "permap_stub"}
    exec(code, names)
    return names


def is_typeddict(tp):
    return isinstance(tp, type) and issubclass(tp, dict) and hasattr(tp, "__required_keys__")


class Checker:
    """Checks values against the stub's types and records the (TypedDict, key) pairs met."""

    def __init__(self, names):
        self.names = names
        self.seen = set()

    def hints(self, tp):
        return typing.get_type_hints(tp, globalns=self.names)

    def returns(self, function):
        return self.hints(function)["return"]

    def check(self, value, tp, where="result"):
        origin, args = typing.get_origin(tp), typing.get_args(tp)
        if is_typeddict(tp):
            assert isinstance(value, dict), f"{where}: a {type(value).__name__}; {tp.__name__} is a dict"
            hints = self.hints(tp)
            missing = sorted(tp.__required_keys__ - set(value))
            undeclared = sorted(set(value) - set(hints))
            assert not missing and not undeclared, f"{where}: {tp.__name__}: missing {missing}, not declared {undeclared}"
            for key, v in value.items():
                self.seen.add((tp.__name__, key))
                self.check(v, hints[key], f"{where}[{key!r}]")
        elif origin is typing.Union:
            failures = []
            for arm in args:
                trial = Checker(self.names)
                try:
                    trial.check(value, arm, where)
                except AssertionError as e:
                    failures.append(str(e))
                    continue
                self.seen |= trial.seen
                return
            raise AssertionError(f"{where}: matches no arm of {tp}: {failures}")
        elif origin is list:
            assert isinstance(value, list), f"{where}: a {type(value).__name__}, not a list"
            for i, v in enumerate(value):
                self.check(v, args[0], f"{where}[{i}]")
        elif origin is typing.Literal:
            assert any(type(value) is type(a) and value == a for a in args), f"{where}: {value!r} is not one of {args}"
        elif tp is float:
            assert isinstance(value, (int, float)) and not isinstance(value, bool), f"{where}: {value!r} is not a float"
        elif tp in (int, str, bool):
            assert type(value) is tp, f"{where}: {value!r} is not a {tp.__name__}"
        elif origin is np.ndarray:
            dtype = typing.get_args(args[1])[0]
            assert isinstance(value, np.ndarray) and value.dtype == dtype, f"{where}: {value!r} is not an array of {dtype}"
        elif tp is type(None):
            assert value is None, f"{where}: {value!r} is not None"
        else:
            raise AssertionError(f"{where}: the checker does not know the type {tp}")

    def declared(self, tp, out=None, elsewhere=()):
        """Every (TypedDict, key) reachable from `tp`, short of the TypedDicts `elsewhere`."""
        out = set() if out is None else out
        if is_typeddict(tp):
            if tp.__name__ in elsewhere or any(name == tp.__name__ for name, _ in out):
                return out
            hints = self.hints(tp)
            out |= {(tp.__name__, k) for k in hints}
            for h in hints.values():
                self.declared(h, out, elsewhere)
        else:
            for arg in typing.get_args(tp):
                if not isinstance(arg, (str, int, bool)):
                    self.declared(arg, out, elsewhere)
        return out

    def assert_all_met(self, tp, elsewhere=()):
        """Every key reachable from `tp` was met (those of the TypedDicts `elsewhere` are met by
        another test)."""
        never = sorted(self.declared(tp, elsewhere=elsewhere) - self.seen)
        assert not never, f"declared in the stub but in no result: {never}"


def test_the_checker_catches_a_missing_and_an_undeclared_key(stub):
    check = Checker(stub)
    good = {"min": [0.0], "max": [1.0]}
    check.check(good, stub["SceneBounds"])
    with pytest.raises(AssertionError, match=r"missing \['max'\], not declared \['maxi'\]"):
        check.check({"min": [0.0], "maxi": [1.0]}, stub["SceneBounds"])
    with pytest.raises(AssertionError, match="is not a float"):
        check.check({"min": ["0"], "max": [1.0]}, stub["SceneBounds"])
    with pytest.raises(AssertionError, match="declared in the stub but in no result"):
        Checker(stub).assert_all_met(stub["SceneBounds"])


def test_no_result_is_typed_any():
    text = STUB.read_text()
    assert "dict[str, Any]" not in text and "Dict[str, Any]" not in text
    # Any appears once: the input of Scene.from_dict (any mapping with the JSON's structure).
    assert text.count("Any]") == 1 and "def from_dict(d: Mapping[str, Any]) -> Scene:" in text


def test_scene_dicts(stub, tmp_path):
    check = Checker(stub)
    voxels = tmp_path / "room.npy"
    grid = np.zeros((4, 20, 20), dtype=np.uint8)
    grid[:, 8:12, 8:12] = 1
    np.save(voxels, grid)
    ply = tmp_path / "scan.ply"
    ply.write_text("ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
                   "0.5 0.5 0.5\n1.0 1.5 0.2\n")
    in_3d = {"dims": 3, "bounds": {"min": [0, 0, 0], "max": [2, 2, 0.4]}, "targets": [{"position": [1.5, 1.5, 0.2]}]}
    (tmp_path / "voxels.json").write_text(json.dumps({**in_3d, "map": {"voxels": "room.npy", "origin": [0, 0, 0], "resolution": 0.1}}))
    (tmp_path / "points.json").write_text(json.dumps({**in_3d, "map": {"points": "scan.ply", "resolution": 0.1, "unknown": "free"}}))
    squared: Dict[str, Any] = dict(permap.Scene.load(scene_path("teaser.json")).to_dict())
    squared["factors"] = {**squared["factors"], "psi_power": 2}
    scenes = [permap.Scene.load(scene_path(n)) for n in ["teaser.json", "multi.json", "room3d.json", "office.json"]]
    scenes += [permap.Scene.load(tmp_path / "voxels.json"), permap.Scene.load(tmp_path / "points.json"), permap.Scene.from_dict(squared)]
    scenes += [permap.Scene.load(scene_path("office3d.json")), octomap_ot_scene(tmp_path)]
    for s in scenes:
        check.check(s.to_dict(), check.returns(permap_stub_method(stub, "Scene", "to_dict")), repr(s))
    check.assert_all_met(stub["SceneDict"])
    occupancy = check.returns(permap_stub_method(stub, "Scene", "occupancy"))
    for s in scenes:
        check.check(s.occupancy(), occupancy, f"{s!r}.occupancy()")
    check.assert_all_met(occupancy)


def octomap_ot_scene(tmp_path):
    from test_maps import chain_scene, one_chain_ot

    (tmp_path / "chain.ot").write_bytes(one_chain_ot(0.5, [1.0, -0.5]))
    return chain_scene(tmp_path, "ot.json", {"octomap": "chain.ot", "occupied_thresh": 0.7})


def permap_stub_method(stub, cls, name):
    member = vars(stub[cls])[name]
    return member.fget if isinstance(member, property) else member


def test_plan_results(stub):
    check = Checker(stub)
    hint = check.returns(stub["plan"])
    for name, pose in [("multi.json", (5.0, 5.0, 0.0)), ("room3d.json", (4.0, 3.0, 1.5, 0.0, 0.0)), ("office.json", (10.0, 6.0, 0.0))]:
        check.check(permap.plan(permap.Scene.load(scene_path(name)), pose, samples=50, backend="cpu"), hint, name)
    # The horizon planner's sequences, both searches, 2D and 3D.
    searches: List[Tuple[str, Tuple[float, ...], Literal["greedy", "mcts"]]] = [
        ("multi.json", (5.0, 5.0, 0.0), "mcts"), ("room3d.json", (4.0, 3.0, 1.5, 0.0, 0.0), "greedy")]
    for name, pose, planner in searches:
        result = permap.plan(permap.Scene.load(scene_path(name)), pose, samples=8, backend="cpu", horizon=2, planner=planner, iterations=10)
        check.check(result, hint, f"{name} horizon 2")
    check.assert_all_met(hint)


def test_experiment_summaries_and_configs(stub):
    check = Checker(stub)
    small: Dict[str, Any] = dict(envs=1, steps=2, candidates=10, backend="cpu", plots=False)
    summary = stub["ExperimentSummary"]
    check.check(permap.experiment(**small), summary, "circles")
    check.check(permap.experiment(world="maps", methods=["Basic", "Visibility", "CompleteVisibility"], **small), summary, "maps")
    check.check(permap.experiment(methods=["Calibrated"], **small), summary, "calibrated")
    check.check(permap.experiment(task="metric", methods=["Basic"], horizon=2, planner="mcts", iterations=5, **small), summary, "horizon")
    part = permap.experiment(task="metric", env_range=(0, 1), **small)
    check.check(part.config, check.returns(permap_stub_method(stub, "ExperimentPart", "config")), "part.config")
    check.check(permap.merge([part]), check.returns(stub["merge"]), "merge")
    check.assert_all_met(summary)


def test_calibrate_results(stub, experiment_log):
    check = Checker(stub)
    hint = check.returns(stub["calibrate"])
    check.check(permap.calibrate("metric", experiment_log(), backend="cpu"), hint, "metric")
    check.check(permap.calibrate("semantic", experiment_log(), backend=None), hint, "semantic")
    # A log of runs with the visibility factor: the fitted block still has no visibility member.
    check.check(permap.calibrate("metric", experiment_log("maps", "CompleteVisibility"), backend=None), hint, "visibility")
    check.assert_all_met(hint)


def test_read_log_results(stub, experiment_log, tmp_path):
    check = Checker(stub)
    hint = check.returns(stub["read_log"])
    check.check(permap.read_log(experiment_log()), hint, "2D")
    # A 3D metric measurement (the simulator's worlds are 2D): yaw, pitch and elevation.
    room = permap.Scene.load(scene_path("room3d.json")).to_dict()
    lines = [
        {"kind": "header", "format": "permap-measurement-log", "version": 1},
        {"kind": "scene", "id": "room", "scene": room},
        {"kind": "measurement", "task": "metric", "scene": "room", "run": "r", "step": 1, "target": 0,
         "view": {"position": [1.0, 1.0, 1.5], "yaw": 0.3, "pitch": -0.1},
         "estimate": {"position": room["targets"][0]["position"], "covariance": room["targets"][0]["covariance"]},
         "z": {"range": 2.0, "bearing": 0.1, "elevation": -0.05}},
    ]
    log = tmp_path / "room.jsonl"
    log.write_text("".join(json.dumps(line) + "\n" for line in lines))
    check.check(permap.read_log(log), hint, "3D")
    check.assert_all_met(hint, elsewhere=("SceneDict",))


def test_adapters(stub):
    check = Checker(stub)
    hint = check.returns(stub["adapters"])
    found = permap.adapters()
    check.check(found, hint)
    if not found:
        if os.environ.get("PERMAP_REQUIRE_GPU") == "1":
            pytest.fail("PERMAP_REQUIRE_GPU=1 but no GPU adapter")
        pytest.skip("SKIP: no GPU adapter, so AdapterInfo's keys are not met")
    check.assert_all_met(hint)
