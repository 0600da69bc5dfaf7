"""Per-step traces of an episode through the runner's loop: the record is the runner's, and
every step's contact, load and agent attributes are kept."""

from vtbench.agents.registry import make_agent
from vtbench.eval.protocols import build_work_list
from vtbench.eval.trace import trace_episode


def test_a_trace_has_a_row_per_step_with_the_envs_contact_and_the_agents_attributes():
    item = build_work_list("quick", tasks="probe", settings="O").items[0]
    item = item.__class__(
        **{**item.to_dict(), "env_kwargs": {**item.env_kwargs, "max_episode_steps": 150}}
    )
    agent = make_agent("expert")
    agent.probe_attribute = [1.0, 2.0]
    record, rows = trace_episode(agent, item, ("probe_attribute", "absent"))
    assert len(rows) == record["steps"] + 1  # the reset, then every step
    assert [r["step"] for r in rows] == list(range(len(rows)))
    assert sum(r["contact"] for r in rows[1:]) == record["contact_steps"]
    assert all(r["probe_attribute"] == [1.0, 2.0] and r["absent"] is None for r in rows)
    assert record["contact_steps"] > 0 and max(r["load_mm"] for r in rows) > 0
