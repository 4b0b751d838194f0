"""permap.calibrate against `permap calibrate` on the same log (a file, or its text) and on the
same simulated training environments, with the CLI's options as keyword arguments; and its
errors."""
import json

import pytest

import permap
from conftest import scene_path


def without_timings(result):
    """The fit's output less the two timings of its evaluator check (they differ run to run)."""
    out = json.loads(json.dumps(result))
    check = out["fit"].get("evaluator")
    if check is not None:
        for key in ("seconds_reduced", "seconds_evaluator"):
            assert isinstance(check.pop(key), float) and key not in check
    return out


def cli_fit(cli, tmp_path, *args):
    out = tmp_path / f"fit-{len(list(tmp_path.iterdir()))}.json"
    cli("calibrate", *args, "--out", out)
    return json.loads(out.read_text())


@pytest.mark.parametrize(
    "task,args,kwargs",
    [
        ("metric", [], {}),
        ("semantic", [], {}),
        ("metric", ["--objective", "filter", "--psi-power", "2", "--level", "0.9", "--held-out", "0.3", "--seed", "5"],
         {"objective": "filter", "psi_power": 2, "level": 0.9, "held_out": 0.3, "seed": 5}),
        ("metric", ["--objective", "filter", "--estimator", "ekf"], {"objective": "filter", "estimator": "ekf"}),
        ("metric", ["--no-truth"], {"no_truth": True}),
        ("semantic", ["--objective", "next", "--psi-power", "1"], {"objective": "next", "psi_power": "1"}),
    ],
)
def test_calibrate_equals_the_cli_on_a_log(cli, tmp_path, experiment_log, task, args, kwargs):
    log = experiment_log()
    want = cli_fit(cli, tmp_path, "--task", task, "--log", log, "--backend", "cpu", *args)
    got = permap.calibrate(task, log, backend="cpu", **kwargs)
    assert without_timings(got) == without_timings(want)
    assert got["task"] == task and set(got) == {"task", "factors", "fit"}
    assert got["fit"]["evaluator"]["path"] == permap.Evaluator("cpu").describe()
    if not kwargs:
        # The fit moved the parameters: the comparison is not of the paper's defaults.
        assert got["fit"]["log_likelihood"]["after"] > got["fit"]["log_likelihood"]["before"]
    # The log's text gives the same fit as its file.
    assert without_timings(permap.calibrate(task, log_text=log.read_text(), backend="cpu", **kwargs)) == without_timings(want)


@pytest.mark.parametrize("world", ["circles", "maps"])
def test_calibrate_equals_the_cli_on_simulated_logs(cli, tmp_path, world):
    common = ["--envs", 2, "--steps", 5, "--seed", 3, "--world", world, "--backend", "none"]
    want = cli_fit(cli, tmp_path, "--task", "metric", *common)
    got = permap.calibrate("metric", envs=2, steps=5, seed=3, world=world, backend=None)
    assert got == want
    assert "evaluator" not in got["fit"]
    if world == "circles":
            assert permap.calibrate("semantic", envs=2, steps=5, seed=3, backend="none") == cli_fit(
            cli, tmp_path, "--task", "semantic", "--envs", 2, "--steps", 5, "--seed", 3, "--backend", "none")


def test_the_fitted_factors_feed_a_scene_and_the_cli(cli, tmp_path, experiment_log):
    fit = permap.calibrate("metric", experiment_log(), backend=None)
    scene = permap.Scene.load(scene_path("teaser.json"))
    fitted = permap.Scene.from_dict({**scene.to_dict(), "factors": fit["factors"]})
    assert fitted.to_dict()["factors"]["occlusion"]["delta"] == fit["fit"]["parameters"]["occlusion.delta"]["value"]
    # permap experiment --factors reads the dict written as JSON.
    path = tmp_path / "metric.json"
    path.write_text(json.dumps(fit))
    cli("experiment", "--task", "metric", "--envs", 1, "--steps", 2, "--candidates", 10, "--methods", "Calibrated",
        "--factors", path, "--no-plots", "--backend", "cpu", "--out", tmp_path / "exp")
    config = json.loads((tmp_path / "exp" / "summary.json").read_text())["config"]
    assert config["calibration"]["metric"] == fit["factors"]


def test_calibrate_errors_name_the_argument(tmp_path, experiment_log):
    log = experiment_log()
    with pytest.raises(ValueError, match="log and log_text: give one of them, not both"):
        permap.calibrate("metric", log, log_text="x")
    with pytest.raises(ValueError, match=r"^envs: describes the simulated log; a log is given"):
        permap.calibrate("metric", log, envs=3)
    with pytest.raises(ValueError, match=r"^world: describes the simulated log"):
        permap.calibrate("metric", log_text=log.read_text(), world="maps")
    with pytest.raises(ValueError, match=r"^held_out: 1 is not in \[0, 1\)"):
        permap.calibrate("metric", log, held_out=1.0)
    with pytest.raises(ValueError, match=r"^objective: unknown objective \"bogus\""):
        permap.calibrate("metric", log, objective="bogus")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"is not one of the metric task"):
        permap.calibrate("metric", log, objective="truth", backend=None)
    with pytest.raises(ValueError, match=r"^psi_power: 3; expected \"auto\", 1 or 2"):
        permap.calibrate("metric", log, psi_power=3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^estimator: .*unknown estimator \"kalman\"; expected ekf, iekf or ukf"):
        permap.calibrate("metric", log, objective="filter", estimator="kalman")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^task: unknown task \"both\""):
        permap.calibrate("both", log)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^world: unknown world"):
        permap.calibrate("metric", world="moon")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^envs: must be at least 1"):
        permap.calibrate("metric", envs=0)
    with pytest.raises(ValueError, match=r"interval level 1.5 is not in \(0, 1\)"):
        permap.calibrate("metric", log, level=1.5, backend=None)
    with pytest.raises(ValueError, match=r"^backend: unknown backend"):
        permap.calibrate("metric", log, backend="cuda")  # type: ignore[arg-type]
    with pytest.raises(FileNotFoundError, match="nowhere.jsonl"):
        permap.calibrate("metric", tmp_path / "nowhere.jsonl")


def test_a_bad_log_raises_log_error(tmp_path, experiment_log):
    lines = experiment_log().read_text().splitlines()
    i = next(i for i, line in enumerate(lines) if json.loads(line)["kind"] == "measurement" and json.loads(line)["task"] == "metric")
    bad = tmp_path / "bad.jsonl"
    bad.write_text("\n".join(lines[:i] + [lines[i].replace('"range":', '"rang":')] + lines[i + 1:]) + "\n")
    with pytest.raises(permap.LogError) as e:
        permap.calibrate("metric", bad)
    assert str(e.value).startswith(f"{bad}: line {i + 1}: z.rang: unknown field `rang`, expected one of")
    assert "\n" not in str(e.value)
    with pytest.raises(permap.LogError, match=r"^<log>: line 1: kind: is \"scene\"; the first line of a log is its header"):
        permap.calibrate("metric", log_text="\n".join(lines[1:]))
