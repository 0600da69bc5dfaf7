"""`vtbench evaluate`, `vtbench list` and the CLI's error messages."""

from __future__ import annotations

import json

import pytest

from vtbench.cli import main


def test_unknown_agent_fails_at_once_with_the_names(capsys):
    assert main(["evaluate", "--agent", "nope"]) == 2
    err = capsys.readouterr().err
    assert "unknown agent 'nope'; valid agents: " in err
    from vtbench.agents.registry import available_agents

    listed = err.split("valid agents: ", 1)[1].strip().split(", ")
    assert listed == sorted(available_agents()) and {"dp", "dp_tactile", "expert"} <= set(listed)


def test_unknown_protocol_and_task(capsys):
    assert main(["evaluate", "--agent", "random", "--protocol", "huge"]) == 2
    assert "valid protocols: ci, full, paper, quick" in capsys.readouterr().err
    assert main(["evaluate", "--agent", "random", "--tasks", "laundry"]) == 2
    assert "unknown task 'laundry'" in capsys.readouterr().err


@pytest.mark.parametrize("what", ["envs", "objects", "sensors", "agents", "protocols"])
def test_list(what, capsys):
    assert main(["list", what]) == 0
    out = capsys.readouterr().out
    expected = {
        "envs": "VT-Probe-v0",
        "objects": "sphere",
        "sensors": "gelsight_mini",
        "agents": "expert",
        "protocols": "paper",
    }[what]
    assert expected in out
    if what == "agents":
        assert "reserved (not installed yet)" in out or "omnivta" in out


def test_list_json(capsys):
    assert main(["list", "protocols", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["protocol"] for r in rows] == [
        "paper",
        "full",
        "quick",
        "ci",
        "transfer-sensor",
        "transfer-embodiment",
    ]
    assert all(len(r["hash"]) == 64 for r in rows)


def test_evaluate_writes_tables_figure_and_video(tmp_path, capsys):
    import cv2

    out = tmp_path / "run"
    argv = [
        "evaluate",
        "--agent",
        "expert",
        "--protocol",
        "ci",
        "--tasks",
        "probe",
        "--out",
        str(out),
        "--video",
        "1",
        "--max-episode-steps",
        "40",
        "--env",
        "placement_range_m=0.01",
        "--no-progress",
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "| Method / setting | Probe O |" in text and "/3)" in text
    assert "3 new episode(s), complete" in text
    for name in (
        "records.jsonl",
        "results.json",
        "table.md",
        "table.csv",
        "table.json",
        "metrics.md",
        "metrics.csv",
        "success.png",
    ):
        assert (out / name).stat().st_size > 0, name
    videos = sorted((out / "videos").glob("*.mp4"))
    assert len(videos) == 1  # the first episode of the one cell
    cap = cv2.VideoCapture(str(videos[0]))
    ok, frame = cap.read()
    assert ok and frame.shape[0] == 240 and frame.shape[1] > 320
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) >= 15
    results = json.loads((out / "results.json").read_text())
    assert [r["video"] is not None for r in results["records"]] == [True, False, False]
    for r in results["records"]:  # --env is an env kwarg of every episode; statistics recorded
        assert r["env_kwargs"]["placement_range_m"] == 0.01
        assert len(r["contact_area_deciles"]) == 10 and "max_lift_mm" in r["stats"]
    metrics = (out / "metrics.md").read_text()
    assert "## Episode statistics" in metrics and "max_lift_mm" in metrics
    # a second run into the same directory needs --resume or --overwrite
    assert main(argv) == 2
    assert "--resume" in capsys.readouterr().err
    assert main([*argv, "--resume"]) == 0
    assert "0 new episode(s), complete" in capsys.readouterr().out
