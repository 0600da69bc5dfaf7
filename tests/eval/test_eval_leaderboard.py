"""The leaderboard: add, render, and the CI regression check (exact and with tolerance)."""

from __future__ import annotations

import json
import shutil

import pytest

from vtbench.cli import main
from vtbench.eval import leaderboard
from vtbench.eval.protocols import build_work_list
from vtbench.eval.runner import evaluate


@pytest.fixture(scope="module")
def board(tmp_path_factory):
    """A leaderboard directory with one committed ci result (the expert on the probe)."""
    root = tmp_path_factory.mktemp("lb")
    wl = build_work_list("ci", tasks="probe", overrides={"max_episode_steps": 80})
    run = evaluate(wl, "expert", out_dir=root / "run")
    assert run.complete
    dest = leaderboard.add_results(root / "run", root / "board")
    assert dest.name == "expert-ci.json"
    return root / "board"


def copy_board(board, tmp_path):
    d = tmp_path / "board"
    shutil.copytree(board, d)
    path = d / "results" / "expert-ci.json"
    return d, path, json.loads(path.read_text())


def write_result_as(d, doc, name, won, privileged=False):
    """``doc`` as agent ``name``'s result with every episode won or lost."""
    copy = json.loads(json.dumps(doc))
    copy["agent"]["name"] = name
    copy["agent"]["env_kwargs"] = {"obs_mode": "rgb_tactile", "privileged": privileged}
    for r in copy["records"]:
        r["success"] = won
    for c in copy["table"]:
        c["successes"], c["success_rate"] = c["n"] * won, float(won)
    (d / "results" / f"{name}-ci.json").write_text(json.dumps(copy))


def test_render(board):
    text = leaderboard.render(board).read_text()
    assert "## Protocol `ci` v1" in text
    assert "| Method / setting | Wipe O |" in text and "Probe O" in text
    assert "| expert (ref.) |" in text  # it reads the privileged state: a reference
    assert "Reference: the paper's real-robot results" in text and "0.80" in text


def test_render_marks_agents_not_significantly_worse_than_the_best(board, tmp_path):
    d, path, doc = copy_board(board, tmp_path)
    path.unlink()
    for name, won in (("winner", True), ("loser", False)):
        write_result_as(d, doc, name, won)
    rows = {}  # the success table's row per agent (the provenance table repeats the names)
    for line in leaderboard.render(d).read_text().splitlines():
        if line.startswith(("| winner |", "| loser |")):
            rows.setdefault(line.split(" | ")[0], line)
    assert sum(r["task"] == "probe" for r in doc["records"]) == 3
    # 3 of 3 against 0 of 3 on the same seeds: exact McNemar p = 0.25, so both stay marked;
    # a cell that only one agent ran is not marked.
    assert "| **1.00" in rows["| winner"] and "| **0.00" in rows["| loser"]
    assert "| not run |" in rows["| winner"] and "**not run**" not in rows["| winner"]


def test_privileged_references_are_marked_and_take_no_part_in_the_bold(board, tmp_path):
    """The expert solves every cell; a method that solves none is still the best method."""
    d, _, doc = copy_board(board, tmp_path)
    write_result_as(d, doc, "expert", True, privileged=True)
    for name in ("method_a", "method_b"):
        write_result_as(d, doc, name, False)
    lines = leaderboard.render(d).read_text().splitlines()
    expert = next(line for line in lines if line.startswith("| expert (ref.) | "))
    method = next(line for line in lines if line.startswith("| method_a | "))
    assert "| 1.00" in expert and "**" not in expert and "| **0.00" in method


def test_runs_of_other_families_merge_into_the_row_a_joint_run_gives(board, tmp_path):
    """Probe and grasp evaluated apart and merged equal them evaluated together."""
    overrides = {"max_episode_steps": 80}
    d, _, _ = copy_board(board, tmp_path)
    wl = build_work_list("ci", tasks="grasp", overrides=overrides)
    assert evaluate(wl, "expert", out_dir=tmp_path / "grasp").complete
    merged = leaderboard.load_results(leaderboard.add_results(tmp_path / "grasp", d, merge=True))
    joint = build_work_list("ci", tasks="grasp,probe", overrides=overrides)
    assert evaluate(joint, "expert", out_dir=tmp_path / "both").complete
    together = leaderboard.load_results(tmp_path / "both")
    assert merged["complete"] and merged["work_list"] == together["work_list"]
    assert not leaderboard.table_diff(merged["table"], together["table"])
    by_key = {r["key"]: r for r in together["records"]}
    assert [r["key"] for r in merged["records"]] == [r["key"] for r in together["records"]]
    assert not any(leaderboard.episode_diff(r, by_key[r["key"]]) for r in merged["records"])
    assert [p["tasks"] for p in merged["merged_from"]] == [["probe"], ["grasp"]]
    # Without --merge the file is replaced by the new run.
    alone = leaderboard.load_results(leaderboard.add_results(tmp_path / "grasp", d))
    assert alone["work_list"]["tasks"] == ["grasp"] and "merged_from" not in alone


def test_a_merge_refuses_another_checkpoint_or_another_episode(board):
    doc = leaderboard.load_results(board / "results" / "expert-ci.json")
    a = json.loads(json.dumps(doc))
    b = json.loads(json.dumps(doc))
    a["agent"]["training"] = {"probe": {"sha256": "a" * 64}}
    b["agent"]["training"] = {"probe": {"sha256": "b" * 64}}
    with pytest.raises(ValueError, match="family 'probe' was run with checkpoint aaaa"):
        leaderboard.merge_results(a, b)
    # A family neither run evaluated may differ (its file was re-trained in between); the
    # merged file names the model of each family from the run that evaluated it.
    a["agent"]["training"]["grasp"] = {"sha256": "c" * 64}
    b["agent"]["training"] = {"probe": {"sha256": "a" * 64}, "grasp": {"sha256": "d" * 64}}
    merged = leaderboard.merge_results(a, b)
    assert merged["agent"]["training"]["probe"]["sha256"] == "a" * 64
    other = json.loads(json.dumps(b))
    other["work_list"]["tasks"], other["records"] = ["grasp"], []
    other["agent"]["training"]["probe"] = {"sha256": "e" * 64}  # re-trained, not re-run here
    merged = leaderboard.merge_results(a, other)
    assert merged["agent"]["training"]["probe"]["sha256"] == "a" * 64
    b["records"][0]["steps"] += 1
    with pytest.raises(ValueError, match="differs between the two runs"):
        leaderboard.merge_results(a, b)
    b["agent"]["name"] = "other"
    with pytest.raises(ValueError, match="different agents"):
        leaderboard.merge_results(a, b)


def test_check_passes_on_unchanged_results(board, capsys):
    assert main(["leaderboard", "check", "--dir", str(board)]) == 0
    out = capsys.readouterr().out
    assert "3 episodes identical" in out and "passed (1 results file(s))" in out


def test_check_fails_on_a_changed_table_number(board, tmp_path, capsys):
    d, path, doc = copy_board(board, tmp_path)
    cell = next(c for c in doc["table"] if c["column"] == "Probe O")
    cell["successes"] = (cell["successes"] + 1) % (cell["n"] + 1)
    path.write_text(json.dumps(doc))
    assert main(["leaderboard", "check", "--dir", str(d)]) == 1
    out = capsys.readouterr()
    assert "FAIL expert-ci.json" in out.out and "FAILED" in out.err
    assert "cell Probe O: successes: committed" in out.out


def test_check_fails_on_a_changed_episode(board, tmp_path):
    d, path, doc = copy_board(board, tmp_path)
    rec = doc["records"][1]  # numbers the table does not summarise: only the episode check sees
    rec["steps"] += 1
    rec["return"] += 0.5
    path.write_text(json.dumps(doc))
    report = leaderboard.check(d)
    assert not report.ok
    text = report.text()
    assert "1 episode(s) differ from the committed results" in text
    assert f"{rec['key']}: steps: committed {rec['steps']}, now {rec['steps'] - 1}" in text
    assert "return: committed" in text


def test_check_fails_when_the_protocol_changed(board, tmp_path):
    d, path, doc = copy_board(board, tmp_path)
    doc["protocol"]["hash"] = "0" * 64
    path.write_text(json.dumps(doc))
    report = leaderboard.check(d)
    assert not report.ok and "protocol changed" in report.text()


def test_check_uses_a_binomial_tolerance_off_machine(board, tmp_path):
    d, path, doc = copy_board(board, tmp_path)
    doc["provenance"]["mujoco"] = "0.0.1"
    # A file recorded before cpu_isa existed: its instruction sets are read from the raw flags.
    del doc["provenance"]["cpu_isa"]
    doc["provenance"]["cpu_flags"] = "sse2"
    path.write_text(json.dumps(doc))
    report = leaderboard.check(d)
    text = report.text()
    assert "binomial tolerance" in text and "mujoco: recorded '0.0.1'" in text
    assert "CPU instruction sets differ" in text
    assert report.ok, text


def test_require_exact_fails_off_machine(board, tmp_path):
    d, path, doc = copy_board(board, tmp_path)
    doc["provenance"]["numpy"] = "0.0.1"
    path.write_text(json.dumps(doc))
    report = leaderboard.check(d, require_exact=True)
    assert not report.ok
    assert "cannot compare bit-exactly here" in report.text()
    assert "numpy: recorded '0.0.1'" in report.text()


def test_cpu_flags_outside_the_instruction_sets_do_not_break_exactness(board, tmp_path):
    d, path, doc = copy_board(board, tmp_path)
    doc["provenance"]["cpu_flags"] += " ibrs_made_up_mitigation"
    path.write_text(json.dumps(doc))
    report = leaderboard.check(d, require_exact=True)
    assert report.ok, report.text()
    assert "episodes identical" in report.text()


def test_binomial_acceptance():
    assert leaderboard.binomial_acceptance(10, 10) == (8, 10)
    lo, hi = leaderboard.binomial_acceptance(5, 10)
    assert lo <= 2 and hi >= 8 and lo > 0 and hi < 10
    assert leaderboard.binomial_acceptance(0, 3) == (0, 2)
    assert leaderboard.binomial_acceptance(3, 3) == (1, 3)


def test_nothing_to_check(tmp_path):
    report = leaderboard.check(tmp_path)
    assert report.ok and report.checked == 0 and "nothing to check" in report.text()


def test_add_refuses_incomplete_runs(tmp_path):
    wl = build_work_list("ci", tasks="probe", overrides={"max_episode_steps": 20})
    evaluate(wl, "random", out_dir=tmp_path / "run", limit=1)
    with pytest.raises(ValueError, match="incomplete"):
        leaderboard.add_results(tmp_path / "run", tmp_path / "board")


@pytest.mark.slow
def test_committed_ci_results_reproduce():
    """`vtbench leaderboard check` on the repository's committed results (CI runs it too)."""
    report = leaderboard.check()
    assert report.ok, report.text()


def test_a_replacing_merge_swaps_the_families_the_run_evaluated(board, tmp_path):
    """A family re-run after its expert or model changed replaces that family's episodes (a
    plain merge refuses them: they differ) and keeps the others."""
    overrides = {"max_episode_steps": 80}
    d, _, _ = copy_board(board, tmp_path)
    wl = build_work_list("ci", tasks="grasp", overrides=overrides)
    assert evaluate(wl, "expert", out_dir=tmp_path / "grasp").complete
    leaderboard.add_results(tmp_path / "grasp", d, merge=True)
    rerun = build_work_list("ci", tasks="grasp", overrides={"max_episode_steps": 80})
    assert evaluate(rerun, "expert", out_dir=tmp_path / "again").complete
    doc = leaderboard.load_results(tmp_path / "again" / "results.json")
    doc["records"][0]["steps"] += 1  # as if the grasp expert had changed
    (tmp_path / "again" / "results.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="differs between the two runs"):
        leaderboard.add_results(tmp_path / "again", d, merge=True)
    merged = leaderboard.load_results(
        leaderboard.add_results(tmp_path / "again", d, merge=True, replace=True)
    )
    grasp = [r for r in merged["records"] if r["task"] == "grasp"]
    assert grasp[0]["steps"] == doc["records"][0]["steps"]
    assert {r["task"] for r in merged["records"]} == {"grasp", "probe"}
    assert [(p["tasks"], p["episodes"]) for p in merged["merged_from"]] == [
        (["probe"], 3),
        (["grasp"], len(grasp)),
    ]
    assert main(["leaderboard", "add", "--replace", str(tmp_path / "again")]) == 2
