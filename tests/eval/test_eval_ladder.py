"""The ladder's verdicts: which limit the paired rungs separate in a family."""

from vtbench.eval.ladder import Rungs, family_verdicts, ladder_markdown

RUNGS = Rungs("s", "st", "i", "it")


def records(wins: list[bool], task: str = "grasp") -> dict:
    return {
        f"k{j}": {
            "key": f"k{j}",
            "task": task,
            "setting": "O",
            "success": w,
            "fail": "" if w else "dropped",
        }
        for j, w in enumerate(wins)
    }


def doc(wins, task="grasp"):
    recs = records(wins, task)
    return {
        "records": list(recs.values()),
        "agent": {"training": {task: {"steps": 10, "train_seconds": 60}}},
    }


def test_state_rungs_below_half_name_imitation():
    recs = {n: records([j < 4 for j in range(20)]) for n in RUNGS.names}
    assert family_verdicts(recs, RUNGS) == ["imitating the expert (best state rung 0.20)"]


def test_an_image_rung_significantly_below_its_state_rung_names_perception_and_touch_is_judged():
    good = records([True] * 18 + [False] * 2)
    bad = records([False] * 20)
    recs = {"s": good, "st": bad, "i": bad, "it": bad}
    v = family_verdicts(recs, RUNGS)
    assert "perceiving the object (without touch: image rung below state rung)" in v
    assert "touch misleads (state pathway)" in v
    recs = {"s": bad, "st": good, "i": bad, "it": bad}
    assert "touch helps (state pathway)" in family_verdicts(recs, RUNGS)
    same = {n: good for n in RUNGS.names}
    assert family_verdicts(same, RUNGS) == ["no limit separated at 0.05"]


def test_the_table_lists_cells_failures_and_training_and_marks_missing_rungs():
    docs = {"s": doc([True, False, False]), "i": doc([False] * 3)}
    text = ladder_markdown(docs, RUNGS, None)
    assert "| grasp | s | Grasp O 1/3 | dropped 2 | 10 steps, 1 min |" in text
    assert "| grasp | st | not run | | |" in text
    assert "- **grasp**: imitating the expert (best state rung 0.33)" in text


def test_a_cell_the_pooled_test_hides_is_named():
    """Touch helps in one cell and misleads in another: neither shows in the family's pool."""

    def cells(o_wins, g_wins):
        recs = records(o_wins)
        for j, w in enumerate(g_wins):
            recs[f"g{j}"] = {"key": f"g{j}", "task": "grasp", "setting": "G", "success": w}
        return recs

    plain = cells([False] * 10, [True] * 10)
    touch = cells([True] * 10, [False] * 10)
    recs = {"s": plain, "st": touch}
    v = family_verdicts(recs, RUNGS)
    assert "touch helps in Grasp O (state pathway)" in v
    assert "touch misleads in Grasp G (state pathway)" in v


def test_the_committed_ladder_table_is_what_the_committed_results_give():
    from pathlib import Path

    from vtbench.eval.leaderboard import load_results

    board = Path(__file__).resolve().parents[2] / "leaderboard"
    rungs = Rungs("dp_state", "dp_tactile_state", "dp", "dp_tactile")
    docs = {
        n: load_results(board / "results" / f"{n}-paper.json")
        for n in rungs.names
        if (board / "results" / f"{n}-paper.json").exists()
    }
    expert = load_results(board / "results" / "expert-paper.json")
    committed = (board / "ladder.md").read_text()
    assert committed == ladder_markdown(docs, rungs, expert) + "\n", (
        "re-make it: vtbench leaderboard ladder --rungs dp_state,dp_tactile_state,dp,dp_tactile "
        "--out leaderboard/ladder.md"
    )
