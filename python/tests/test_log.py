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


def test_a_bad_log_names_the_line_and_the_field(tmp_path):
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"kind": "header", "format": "permap-measurement-log", "version": 7}\n')
    with pytest.raises(permap.SceneError, match=r"bad.jsonl: line 1: version"):
        permap.read_log(bad)
