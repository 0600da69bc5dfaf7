"""The recovery comparison: contact lost after the P push, recovery steps, paired sign test."""

import pytest

from vtbench.eval.recovery import agent_rows, paired_recovery, recovery_markdown


def doc(name: str, episodes: list[tuple[bool, int | None] | None], seed_offset: int = 0) -> dict:
    """Peel P episodes: (contact broke, recovery steps) or None for an unperturbed one."""
    records = []
    for j, ep in enumerate(episodes):
        r = {"key": f"peel/P/{j}", "task": "peel", "setting": "P", "seed": j + seed_offset}
        r.update(success=j % 2 == 0, perturbation_step=None, contact_broken=None)
        r["recovery_steps"] = None
        if ep is not None:
            r["perturbation_step"] = 100
            r["contact_broken"], r["recovery_steps"] = ep
        records.append(r)
    return {
        "agent": {"name": name},
        "protocol": {"name": "paper", "version": 1, "hash": "h"},
        "records": records,
        "table": [{"task": "peel", "setting": "P"}],
    }


def test_rows_count_broken_and_recovered_episodes_of_the_perturbed_ones():
    d = doc("a", [(True, 12), (True, None), (False, None), None])
    (row,) = agent_rows(d)
    assert row["perturbed"] == 3
    assert (row["contact_broken"], row["recovered"]) == (2, 1)
    assert row["recovery_steps"] == [12]
    assert row["successes"] == 2  # episodes 0 and 2 of the perturbed


def test_pairs_use_only_episodes_both_lost_contact_in_and_count_the_faster():
    a = doc("reflex", [(True, 10), (True, 12), (True, 30), (False, None), (True, 8)])
    b = doc("slow", [(True, 90), (True, 60), (True, 20), (True, 40), (True, None)])
    (cell,) = paired_recovery(a, b)
    assert cell["pairs"] == 3
    assert (cell["faster_a"], cell["faster_b"]) == (2, 1)
    assert cell["steps_a"] == [10, 12, 30] and cell["steps_b"] == [90, 60, 20]
    assert cell["p_value"] == pytest.approx(1.0)


def test_unpaired_runs_and_runs_without_perturbations_are_errors():
    a = doc("a", [(True, 10)])
    with pytest.raises(ValueError, match="not paired"):
        paired_recovery(a, doc("b", [(True, 10)], seed_offset=5))
    with pytest.raises(ValueError, match="run a P protocol"):
        recovery_markdown([doc("a", [None, None])])


def test_markdown_has_the_agent_table_and_a_paired_table_per_other_agent():
    a = doc("reflex", [(True, 10), (True, 12)])
    b = doc("slow", [(True, 90), (True, 60)])
    text = recovery_markdown([a, b])
    assert "| Peel P | reflex | 2 | 1 | 2 | 2 | 11 (10-12) |" in text
    assert "| Peel P | 2 | 11 (10-12) | 75 (60-90) | 2 | 0 | 0.5 |" in text
