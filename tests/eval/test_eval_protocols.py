"""Protocols as data: the paper's O/G/P counts, hashes, seeds and work lists."""

from __future__ import annotations

import collections
import dataclasses
import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from vtbench.core.errors import UnknownNameError
from vtbench.core.task import UNSEEN_HEIGHTS, Task
from vtbench.eval import protocols as P

# If one of these changes on purpose, bump the protocol's version and update the hash here.
PINNED = {
    "paper": "52273048c8b434b40ae1e8a60077f595fe1714ace28ebbd347e61ab0f9766bd7",
    "full": "0b25382731cd27d18214e2d6e1ef9df6c4d9053fd9f753cdbd26806229abf921",
    "quick": "eaa56e2debddf4950958e2a7d2646ffc9bec03d4c1af919de61448c502d96198",
    "ci": "1932584f075333afb6d21c76a6b71e9a1e7dc6375bfec50a3384c3461eea2a6e",
    "transfer-sensor": "17c2f0acb08c56e8ff6b106565052f13c0224ba06598621448bd13c0c16dab79",
    "transfer-embodiment": "3b7fa98f55abc10a20022facf114f1fca79810aea362fcf23ca8d5dae49c4591",
}

# The paper's evaluation objects (its object table).
EVAL_OBJECTS = {
    "wipe": ("vase_a", "vase_b", "vase_c", "vase_d"),
    "peel": ("cucumber", "chinese_yam", "radish"),
    "cut": ("cucumber", "chinese_yam", "pepper", "banana"),
    "assembly": ("usb_red", "usb_silver"),
    "grasp": ("blueberry", "strawberry", "grape", "cherry_tomato"),
    "adjust": ("cuboid", "cylinder"),
}


@dataclass(frozen=True)
class FakeConfig:
    object: str = "a"
    height_offset: float | None = None
    tool: str = "knife"


def fake_registry(names=tuple(EVAL_OBJECTS)) -> dict[str, type]:
    out = {}
    for name in names:
        out[name] = type(
            f"Fake{name}",
            (Task,),
            {
                "name": name,
                "Config": FakeConfig,
                "eval_objects": EVAL_OBJECTS[name],
                "objects": dict.fromkeys(EVAL_OBJECTS[name]),
                "perturbation_body": "thing",
            },
        )
    return out


def counts(worklist):
    return collections.Counter(i.cell for i in worklist.items)


def test_paper_protocol_counts_match_the_paper():
    wl = P.build_work_list("paper", registry=fake_registry())
    c = counts(wl)
    for task, objs in EVAL_OBJECTS.items():
        assert c[(task, "O")] == 10 * len(objs)
    for task in ("wipe", "peel", "assembly", "adjust"):
        assert c[(task, "G")] == 2 * 5 * len(EVAL_OBJECTS[task])
    assert c[("cut", "G")] == 10 * 4
    for task in ("wipe", "peel", "cut", "assembly"):
        assert c[(task, "P")] == 10
    assert ("grasp", "G") not in c and ("grasp", "P") not in c and ("adjust", "P") not in c
    assert sum(c.values()) == 380
    assert wl.notes == {}
    assert [f"{t} {s}" for t, s in wl.columns] == [f"{t} {s}" for t, s in P.PAPER_COLUMNS]

    by_key = {i.key: i for i in wl.items}
    assert len(by_key) == len(wl.items)
    g = [i for i in wl.items if i.cell == ("wipe", "G") and i.object == "vase_a"]
    assert sorted({i.env_kwargs["height_offset"] for i in g}) == list(UNSEEN_HEIGHTS)
    assert collections.Counter(i.env_kwargs["height_offset"] for i in g) == {0.04: 5, 0.06: 5}
    assert {i.env_kwargs["tool"] for i in wl.items if i.cell == ("cut", "G")} == {"small_knife"}
    o = [i for i in wl.items if i.setting == "O"]
    assert all("height_offset" not in i.env_kwargs and not i.perturbations for i in o)
    p = [i for i in wl.items if i.cell == ("peel", "P")]
    assert {i.object for i in p} == {"cucumber"}  # the first evaluation object
    assert [i.perturbations[0]["direction"] for i in p] == ["up", "down"] * 5
    pert = p[0].perturbations[0]
    assert pert["kind"] == "vertical_displacement" and pert["distance_m"] == 0.02
    assert pert["after_contact_steps"] == 30
    from vtbench.perturb import from_dict

    from_dict(pert)  # a valid perturbation spec


def test_presets():
    reg = fake_registry()
    full = counts(P.build_work_list("full", registry=reg))
    quick = counts(P.build_work_list("quick", registry=reg))
    ci = counts(P.build_work_list("ci", registry=reg))
    assert full[("wipe", "O")] == 50 * 4 and full[("wipe", "G")] == 50 * 4 * 2
    assert full[("cut", "P")] == 50
    assert quick[("wipe", "O")] == 2 * 4 and quick[("wipe", "G")] == 2 * 4 * 2
    assert quick[("assembly", "P")] == 2
    assert set(ci.values()) == {1} and len(ci) == 15  # one episode per paper cell
    ci_wl = P.build_work_list("ci", registry=reg)
    assert ci_wl.notes[("probe", "O")] == P.NOT_INSTALLED  # probe not in this fake registry


def test_tasks_not_installed_are_noted_and_skipped():
    wl = P.build_work_list("paper", registry=fake_registry(("wipe", "grasp")))
    assert {i.task for i in wl.items} == {"wipe", "grasp"}
    assert wl.notes[("cut", "O")] == P.NOT_INSTALLED
    assert wl.notes[("adjust", "G")] == P.NOT_INSTALLED
    assert ("adjust", "P") not in wl.notes
    assert len(wl.columns) == 15


def test_missing_kwarg_is_a_note():
    @dataclass(frozen=True)
    class NoTool:
        object: str = "a"
        height_offset: float | None = None

    reg = fake_registry(("cut",))
    reg["cut"] = type("C", (reg["cut"],), {"Config": NoTool})
    wl = P.build_work_list("paper", registry=reg)
    assert "no 'tool' kwarg" in wl.notes[("cut", "G")]
    assert counts(wl)[("cut", "O")] == 40


def test_restricting_tasks_and_settings_and_probe():
    wl = P.build_work_list("quick", tasks="probe")
    assert {i.cell for i in wl.items} == {("probe", "O")}
    assert len(wl.items) == 3 * 2
    assert wl.columns == [("probe", "O")]
    assert {i.env_kwargs["indenter"] for i in wl.items} == {"box", "cylinder", "sphere"}
    wl = P.build_work_list("paper", tasks=["wipe", "cut"], settings="G,P", registry=fake_registry())
    assert {i.cell for i in wl.items} == {("wipe", "G"), ("wipe", "P"), ("cut", "G"), ("cut", "P")}
    with pytest.raises(UnknownNameError, match=r"valid tasks: .*probe"):
        P.build_work_list("paper", tasks="laundry")
    with pytest.raises(UnknownNameError, match="valid settings"):
        P.build_work_list("paper", settings="X")
    with pytest.raises(UnknownNameError, match="valid protocols: ci, full, paper, quick"):
        P.get_protocol("nope")
    wl = P.build_work_list("ci", tasks="probe", overrides={"max_episode_steps": 50})
    assert all(i.env_kwargs["max_episode_steps"] == 50 for i in wl.items)


def test_hashes_are_pinned_and_stable_across_processes():
    assert {n: p.hash for n, p in P.PROTOCOLS.items()} == PINNED
    code = (
        "from vtbench.eval.protocols import PROTOCOLS;"
        "print(' '.join(p.hash for p in PROTOCOLS.values()))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        env={"PYTHONHASHSEED": "123", "PATH": "/usr/bin:/bin"},
    )
    assert out.stdout.split() == [PINNED[n] for n in P.PROTOCOLS]


def test_hash_detects_changes():
    paper = P.PROTOCOLS["paper"]
    assert dataclasses.replace(paper, description="reworded").hash == paper.hash
    assert dataclasses.replace(paper, version=2).hash != paper.hash
    rules = list(paper.rules)
    rules[0] = dataclasses.replace(rules[0], trials=11)
    assert dataclasses.replace(paper, rules=tuple(rules)).hash != paper.hash
    rules = list(paper.rules)
    p_rule = next(i for i, r in enumerate(rules) if r.setting == "P")
    rules[p_rule] = dataclasses.replace(rules[p_rule], direction="random")
    assert dataclasses.replace(paper, rules=tuple(rules)).hash != paper.hash
    assert P.PROTOCOLS["quick"].hash != paper.hash
    assert paper.to_dict()["hash"] == paper.hash


def test_seeds_are_deterministic_disjoint_and_distinct():
    a = P.build_work_list("paper", registry=fake_registry())
    b = P.build_work_list("paper", registry=fake_registry())
    assert [i.seed for i in a.items] == [i.seed for i in b.items]
    assert a.hash == b.hash
    seeds = [i.seed for i in a.items]
    assert len(set(seeds)) == len(seeds)
    assert all(P.is_evaluation_seed(s) for s in seeds)
    lo, hi = P.EVAL_SEED_RANGE
    assert P.is_evaluation_seed(lo) and not P.is_evaluation_seed(hi)
    assert not any(P.is_evaluation_seed(s) for s in (0, 1, 42, 99_999_999, 10**9))
    assert P.derive_seed("paper", "wipe", "O", "vase_a", 3) == P.derive_seed(
        "paper", "wipe", "O", "vase_a", 3
    )
    assert P.derive_seed("paper", "wipe", "O", "vase_a", 3) != P.derive_seed(
        "paper", "wipe", "O", "vase_a", 4
    )
    q = P.build_work_list("quick", registry=fake_registry())
    assert not set(seeds) & {i.seed for i in q.items}  # seeds depend on the protocol name
    # a work item survives a JSON round trip
    item = a.items[-1]
    assert P.WorkItem.from_dict(item.to_dict()) == item


PROTOCOL_FILES = sorted((Path(__file__).resolve().parents[2] / "docs" / "protocols").glob("*.json"))


@pytest.mark.parametrize("path", PROTOCOL_FILES, ids=lambda p: p.name)
def test_protocol_files_build_and_reuse_the_paper_perturbation(path):
    """A protocol defined as data loads, hashes, expands for the installed tasks, and any vertical
    displacement it applies is the benchmark's P (distance, trigger, duration)."""
    proto = P.get_protocol(str(path))
    assert proto.name not in P.PROTOCOLS and len(proto.hash) == 64
    assert P.protocol_from_dict(proto.to_dict()).hash == proto.hash
    assert P.build_work_list(proto).items
    paper_p = next(r.perturbation for r in P.PROTOCOLS["paper"].rules if r.perturbation)
    for rule in proto.rules:
        if rule.perturbation and rule.perturbation["kind"] == "vertical_displacement":
            assert rule.perturbation == paper_p


def test_a_protocol_file_may_not_take_a_builtin_name(tmp_path):
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(P.PROTOCOLS["quick"].to_dict()))
    with pytest.raises(ValueError, match="built-in protocol"):
        P.get_protocol(str(path))


def test_transfer_targets_are_the_registered_sensors_and_embodiments():
    from vtbench.sensors.specs import SENSORS
    from vtbench.sim.embodiments import EMBODIMENTS

    assert set(P.SENSORS) == set(SENSORS) and set(P.EMBODIMENTS) == set(EMBODIMENTS)


@pytest.mark.parametrize(
    "name,field,targets",
    [
        ("transfer-sensor", "sensor", P.SENSORS),
        ("transfer-embodiment", "embodiment", P.EMBODIMENTS),
    ],
)
def test_a_transfer_protocol_runs_the_same_episodes_once_per_target(name, field, targets):
    proto = P.PROTOCOLS[name]
    assert proto.settings == targets and proto.transfer == field
    wl = P.build_work_list(name)
    per_object = sum(len(EVAL_OBJECTS[t]) for t in P.FAMILIES) * P.TRANSFER_TRIALS
    assert len(wl.items) == per_object * len(targets)
    assert wl.columns == [(t, s) for t in P.FAMILIES for s in targets]
    by_target = collections.defaultdict(dict)
    for item in wl.items:
        assert item.env_kwargs[field] == item.setting and item.transfer == (field,)
        by_target[item.setting][(item.task, item.object, item.trial)] = item.seed
    first = by_target[targets[0]]
    assert all(by_target[t] == first for t in targets)  # paired across targets
    assert len(set(first.values())) == len(first)
    with pytest.raises(UnknownNameError, match="'O'"):
        P.build_work_list(name, settings="O")
    restored = P.protocol_from_dict({**proto.to_dict(), "name": f"my-{name}"})
    assert (restored.settings, restored.transfer) == (proto.settings, proto.transfer)


def test_the_paper_settings_leave_no_transfer_trace():
    """O/G/P protocols hash and list their items as before transfer protocols existed."""
    for name in ("paper", "full", "quick", "ci"):
        content = P.PROTOCOLS[name].content()
        assert "settings" not in content and "transfer" not in content
    item = P.build_work_list("ci").items[0]
    assert "transfer" not in item.to_dict() and P.WorkItem.from_dict(item.to_dict()) == item


def test_the_tuning_protocol_covers_the_paper_cells_on_seeds_no_builtin_protocol_runs():
    """Learned agents are tuned on docs/protocols/tuning.json, never on the paper's seeds."""
    from pathlib import Path

    from vtbench.eval.protocols import PROTOCOLS, build_work_list

    path = Path(__file__).resolve().parents[2] / "docs" / "protocols" / "tuning.json"
    tuning = build_work_list(str(path))
    assert {i.cell for i in tuning.items} == {i.cell for i in build_work_list("paper").items}
    seeds = {i.seed for i in tuning.items}
    for name in PROTOCOLS:
        assert not seeds & {i.seed for i in build_work_list(name).items}, name
