"""Paired comparisons: the exact McNemar test, pairing rules, the CLI and the leaderboard marks."""

import json

import pytest
from scipy.stats import binomtest

from vtbench.cli import main
from vtbench.eval.compare import comparison, mcnemar_exact, not_worse_than_best, paired_cells
from vtbench.eval.tables import column_name

PROTOCOL = {"name": "toy", "version": 1, "hash": "f" * 64}


def results(name: str, outcomes: dict[tuple[str, str], list[bool]], protocol=PROTOCOL) -> dict:
    """A minimal results document: per (task, setting), one record per trial with seed = trial."""
    records, table = [], []
    for (task, setting), wins in outcomes.items():
        for trial, won in enumerate(wins):
            records.append(
                {
                    "key": f"{task}/{setting}/{trial}",
                    "seed": trial,
                    "task": task,
                    "setting": setting,
                    "success": won,
                }
            )
        table.append(
            {
                "column": column_name(task, setting),
                "task": task,
                "setting": setting,
                "n": len(wins),
                "success_rate": sum(wins) / len(wins),
            }
        )
    return {"agent": {"name": name}, "protocol": protocol, "records": records, "table": table}


@pytest.mark.parametrize("only_a,only_b", [(0, 0), (1, 0), (3, 3), (9, 1), (0, 12), (17, 30)])
def test_mcnemar_exact_is_the_two_sided_binomial_test_of_the_discordant_pairs(only_a, only_b):
    expected = 1.0 if only_a + only_b == 0 else binomtest(only_a, only_a + only_b, 0.5).pvalue
    assert mcnemar_exact(only_a, only_b) == pytest.approx(expected, rel=1e-12)


def test_a_constructed_pair_gives_the_known_counts_and_p_values():
    # Wipe O: A wins all 10, B none -> p = 2 / 2**10. Wipe G: same outcomes -> no information.
    # Peel O: rates 0.5 vs 0.5 but on different seeds -> 10 discordant pairs split 5/5 -> p = 1.
    same = [True, False] * 5
    a = results("a", {("wipe", "O"): [True] * 10, ("wipe", "G"): same, ("peel", "O"): same})
    b = results(
        "b",
        {("wipe", "O"): [False] * 10, ("wipe", "G"): same, ("peel", "O"): [not s for s in same]},
    )
    cells = {c.column: c for c in paired_cells(a, b)}
    assert (cells["Wipe O"].only_a, cells["Wipe O"].only_b) == (10, 0)
    assert cells["Wipe O"].p_value == pytest.approx(2 / 2**10)
    assert cells["Wipe O"].verdict() == "A better"
    assert (cells["Wipe G"].both, cells["Wipe G"].neither, cells["Wipe G"].p_value) == (5, 5, 1.0)
    assert (cells["Peel O"].only_a, cells["Peel O"].only_b, cells["Peel O"].p_value) == (5, 5, 1.0)
    assert cells["Peel O"].verdict() == "no significant difference"
    pooled = comparison(a, b)["all"]
    assert (pooled["n"], pooled["only_a"], pooled["only_b"]) == (30, 15, 5)
    assert pooled["p_value"] == pytest.approx(binomtest(15, 20, 0.5).pvalue)


def test_only_episodes_both_agents_ran_are_paired():
    a = results("a", {("wipe", "O"): [True] * 4, ("grasp", "O"): [True] * 3})
    b = results("b", {("wipe", "O"): [True, False]})
    cells = {c.column: c for c in paired_cells(a, b)}
    assert cells["Wipe O"].n == 2 and cells["Grasp O"].n == 0
    assert cells["Grasp O"].verdict() == "not paired"


def test_unpaired_runs_are_refused():
    a = results("a", {("wipe", "O"): [True]})
    other = results("b", {("wipe", "O"): [True]}, protocol={**PROTOCOL, "hash": "0" * 64})
    with pytest.raises(ValueError, match="same protocol version"):
        paired_cells(a, other)
    reseeded = results("b", {("wipe", "O"): [True]})
    reseeded["records"][0]["seed"] = 99
    with pytest.raises(ValueError, match="not paired"):
        paired_cells(a, reseeded)


def test_not_worse_than_best_keeps_ties_and_insignificant_gaps_only():
    best = results("best", {("wipe", "O"): [True] * 12})
    close = results("close", {("wipe", "O"): [True] * 10 + [False] * 2})
    bad = results("bad", {("wipe", "O"): [False] * 12})
    tied = results("tied", {("wipe", "O"): [True] * 12})
    alone = results("alone", {("peel", "O"): [False]})
    marks = not_worse_than_best([best, close, bad, tied, alone])
    assert marks["Wipe O"] == {"best", "close", "tied"}
    assert "Peel O" not in marks  # one agent: nothing to compare


def test_cli_compares_the_committed_ci_results_of_expert_and_random(capsys):
    assert main(["leaderboard", "compare", "expert", "random", "--protocol", "ci", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["a"] == "expert" and out["b"] == "random"
    n = out["all"]["n"]
    assert n > 0 and out["all"]["only_a"] == n and out["all"]["only_b"] == 0
    assert out["all"]["p_value"] == pytest.approx(2 / 2**n)
    assert main(["leaderboard", "compare", "expert", "random", "--protocol", "ci"]) == 0
    assert "| cell | paired | expert | random |" in capsys.readouterr().out


def test_cli_names_the_missing_results(capsys):
    assert main(["leaderboard", "compare", "expert", "nobody", "--protocol", "ci"]) == 2
    err = capsys.readouterr().err
    assert "nobody" in err and "vtbench evaluate --agent nobody --protocol ci" in err


def test_an_agent_name_that_is_also_a_folder_resolves_to_its_committed_results(
    tmp_path, monkeypatch
):
    from vtbench.eval.compare import resolve_results

    (tmp_path / "expert").mkdir()  # e.g. the repository's omnivta/ beside the working directory
    monkeypatch.chdir(tmp_path)
    assert resolve_results("expert", "ci").name == "expert-ci.json"
    (tmp_path / "expert" / "results.json").write_text("{}")  # a run directory wins
    assert resolve_results("expert", "ci").resolve() == tmp_path / "expert"
