"""permap.read_log: the measurement log that `permap experiment --log` writes, read back from Python
(docs/design/LOG.md)."""
import json

import pytest

import permap


def test_read_log_matches_the_file(cli, tmp_path):
    log = tmp_path / "run.jsonl"
    out = tmp_path / "exp"
    cli("experiment", "--task", "all", "--envs", "1", "--steps", "4", "--methods", "Complete",
        "--no-plots", "--backend", "cpu", "--out", str(out), "--log", str(log))
    lines = [json.loads(l) for l in log.read_text().splitlines() if l.strip()]
    scenes = {l["id"]: l["scene"] for l in lines if l["kind"] == "scene"}
    measured = [l for l in lines if l["kind"] == "measurement"]
    got = permap.read_log(log)
    assert len(got) == len(measured) > 0
    assert {m["task"] for m in got} == {"metric", "semantic"}
    for m, line in zip(got, measured):
        assert m["scene"] == scenes[line["scene"]]
        assert {k: v for k, v in m.items() if k != "scene"} == {k: v for k, v in line.items() if k != "scene"}
        if m["task"] == "metric":
            assert len(m["estimate"]["covariance"]) == 2 and "range" in m["z"]
        else:
            assert abs(sum(m["z"]["class_probs"]) - 1.0) < 1e-9 and "class" in m["truth"]


HEADER = '{"kind": "header", "format": "permap-measurement-log", "version": 1}'


@pytest.mark.parametrize(
    "lines,message",
    [
        (['{"kind": "header", "format": "permap-measurement-log", "version": 7}'], "line 1: version: is 7; this reader reads version 1"),
        ([], "line 1: (file): is empty; a log starts with its header line"),
        ([HEADER, "{not json"], "line 2: (line): is not JSON: "),
        ([HEADER, '{"kind": "scene", "id": "s", "scene": {"dims": 2, "targets": [{"position": [1, 2, 3]}]}}'],
         "line 2: scene: targets[0].position: has 3 components; a 2D scene expects 2"),
        ([HEADER, '{"kind": "measurement", "task": "metric", "scene": "nope", "run": "r", "step": 0, "target": 0, '
                  '"view": {"position": [0, 0], "heading": 0}, "estimate": {}, "z": {}}'],
         'line 2: scene: "nope" is not the id of a scene line above this one'),
        ([HEADER, HEADER], "line 2: kind: a second header"),
    ],
)
def test_a_bad_log_raises_log_error_naming_the_file_the_line_and_the_field(tmp_path, lines, message):
    assert issubclass(permap.LogError, ValueError) and not issubclass(permap.LogError, permap.SceneError)
    bad = tmp_path / "bad.jsonl"
    bad.write_text("".join(line + "\n" for line in lines))
    with pytest.raises(permap.LogError) as e:
        permap.read_log(bad)
    text = str(e.value)
    assert text.startswith(f"{bad}: {message}"), text
    assert "\n" not in text


def test_a_log_whose_scene_names_a_missing_map(tmp_path):
    log = tmp_path / "run.jsonl"
    scene = '{"dims": 2, "targets": [{"position": [1, 2]}], "map": {"occupancy": "gone.yaml"}}'
    log.write_text(HEADER + "\n" + '{"kind": "scene", "id": "s", "scene": ' + scene + "}\n")
    # The map file's own error (naming it), as Scene.load raises it.
    with pytest.raises(permap.SceneError, match=r"gone.yaml: \(file\): cannot be read"):
        permap.read_log(log)
