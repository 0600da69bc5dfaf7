"""Evaluation protocols as data: the paper's O / G / P settings, presets, seeds and work lists.

A :class:`Protocol` is a list of :class:`Rule` s, each "setting S on tasks T: these objects, these
env-kwarg variants, N trials per object and variant, these perturbations". It has a name, a version
and a sha256 hash of its canonical JSON content (everything that decides the work list: rules,
default tasks, the seed scheme and range; not the prose). Changing a preset changes its hash; bump
its version with it so old results are visibly of another protocol.

The paper's protocol (section "Overall Performance"):

- O, object diversity, all six tasks: each evaluation object at a random position (the task's own
  placement randomisation), 10 trials per object.
- G, generalisation: wipe / peel / assembly / adjust at the two unseen heights
  (``vtbench.core.task.UNSEEN_HEIGHTS``, kwarg ``height_offset``), 5 trials per object per height;
  cut with the unseen smaller knife (kwarg ``tool="small_knife"``), 10 trials per object.
- P, perturbation robustness: wipe / peel / cut / assembly, the first evaluation object, 10 trials,
  the object displaced 2 cm vertically during the interaction phase (a ``VerticalDisplacement``
  triggered after 30 control steps in contact), up and down alternating by trial.

Presets: ``paper`` (exactly that), ``full`` (50 trials per object and variant), ``quick`` (2 per
object and variant), ``ci`` (1 trial per table cell on a fixed subset: the first evaluation object
and the first variant; plus the probe task, a regression check that runs today).

"Trials per cell" counts the paper's unit: per object (O, P) and per object and variant (G).

Seeds are a pure function of (protocol name, task, setting, object, trial index): sha256 of that
tuple, mapped into :data:`EVAL_SEED_RANGE`, a range disjoint from every seed data collection may use
(the collector checks its seeds with :func:`is_evaluation_seed`).

The VT-Probe-v0 reference task is in every preset with an O setting only; it is run by default in
``ci`` and on request (``--tasks probe``) in the others. Tasks that are not installed yet are
skipped with the note "n/a: task not installed" in the table, so a protocol works with any subset
of the families.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

from vtbench.core.errors import unknown_name
from vtbench.core.task import UNSEEN_HEIGHTS

# Evaluation seeds live in [10**8, 2 * 10**8); data collection must never use one of them.
EVAL_SEED_RANGE = (10**8, 2 * 10**8)
SEED_SCHEME = "sha256(protocol/task/setting/object/trial) mod range, v1"

FAMILIES = ("wipe", "peel", "cut", "assembly", "grasp", "adjust")
DEV_TASKS = ("probe",)
SETTINGS = ("O", "G", "P")
# The training-context fields a transfer protocol may vary, and their values (a test checks these
# against the sensor and embodiment registries).
TRANSFER_FIELDS = ("sensor", "embodiment")
SENSORS = ("xense", "gelsight_mini", "tac3d")
EMBODIMENTS = ("xarm7", "tacumi")
TRANSFER_TRIALS = 5  # per evaluation object and target: half the paper's O count, CPU-sized
TRANSFER_SEED_SETTING = "transfer"  # every target of a transfer protocol runs the same seeds
SETTING_TITLES = {"O": "object diversity", "G": "generalisation", "P": "perturbation robustness"}
TASK_TITLES = {
    "wipe": "Wipe",
    "peel": "Peel",
    "cut": "Cut",
    "assembly": "Assembly",
    "grasp": "Grasp",
    "adjust": "Adjust",
    "probe": "Probe",
}
# The columns of the paper's success table, in its order.
PAPER_COLUMNS: tuple[tuple[str, str], ...] = (
    ("wipe", "O"),
    ("wipe", "G"),
    ("wipe", "P"),
    ("peel", "O"),
    ("peel", "G"),
    ("peel", "P"),
    ("cut", "O"),
    ("cut", "G"),
    ("cut", "P"),
    ("assembly", "O"),
    ("assembly", "G"),
    ("assembly", "P"),
    ("grasp", "O"),
    ("adjust", "O"),
    ("adjust", "G"),
)

P_DISTANCE_M = 0.02
P_AFTER_CONTACT_STEPS = 30
P_DURATION_S = 0.1

NOT_INSTALLED = "n/a: task not installed"


def is_evaluation_seed(seed: int) -> bool:
    """True if ``seed`` lies in the evaluation seed range (data collection must avoid it)."""
    lo, hi = EVAL_SEED_RANGE
    return lo <= int(seed) < hi


def derive_seed(protocol: str, task: str, setting: str, obj: str, trial: int) -> int:
    """The evaluation seed of one trial: a hash of its coordinates mapped into the range."""
    lo, hi = EVAL_SEED_RANGE
    digest = hashlib.sha256(f"{protocol}/{task}/{setting}/{obj}/{int(trial)}".encode()).digest()
    return lo + int.from_bytes(digest[:8], "big") % (hi - lo)


@dataclass(frozen=True)
class Variant:
    """One env-kwarg variant of a setting (e.g. an unseen height); ``label`` names it in records."""

    label: str
    kwargs: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, "kwargs": dict(sorted(self.kwargs.items()))}


DEFAULT_VARIANT = Variant("default")
HEIGHT_VARIANTS = tuple(
    Variant(f"height_{h:g}", {"height_offset": float(h)}) for h in UNSEEN_HEIGHTS
)
SMALL_KNIFE = Variant("small_knife", {"tool": "small_knife"})


@dataclass(frozen=True)
class Rule:
    """Setting ``setting`` on ``tasks``: ``trials`` per object and variant.

    ``objects``: "eval" (every evaluation object) or "first" (the first one, the representative).
    ``perturbation``: a perturbation spec dict applied in every trial; with ``direction=
    "alternate"`` a vertical displacement goes up on even and down on odd trials, with "random" its
    direction is drawn from the episode seed.
    """

    setting: str
    tasks: tuple[str, ...]
    trials: int
    objects: str = "eval"
    variants: tuple[Variant, ...] = (DEFAULT_VARIANT,)
    perturbation: dict[str, Any] | None = None
    direction: str = "alternate"

    def __post_init__(self):
        if self.objects not in ("eval", "first"):
            raise ValueError(f"rule objects={self.objects!r}; valid: eval, first")
        if self.direction not in ("alternate", "random"):
            raise ValueError(f"rule direction={self.direction!r}; valid: alternate, random")
        if self.trials < 1 or not self.variants:
            raise ValueError("a rule needs at least one trial and one variant")

    def to_dict(self) -> dict[str, Any]:
        return {
            "setting": self.setting,
            "tasks": list(self.tasks),
            "trials": self.trials,
            "objects": self.objects,
            "variants": [v.to_dict() for v in self.variants],
            "perturbation": dict(sorted(self.perturbation.items())) if self.perturbation else None,
            "direction": self.direction,
        }

    def perturbations_for(self, trial: int) -> list[dict[str, Any]]:
        if not self.perturbation:
            return []
        p = dict(self.perturbation)
        if p.get("kind") == "vertical_displacement":
            if self.direction == "alternate":
                p["direction"] = "up" if trial % 2 == 0 else "down"
            else:
                p["direction"] = "random"
        return [p]


@dataclass(frozen=True)
class Protocol:
    """A named, versioned, hashed list of rules.

    ``settings`` are the protocol's table settings in column order (the paper's O, G, P unless a
    protocol names its own). ``transfer`` names the training-context field a transfer protocol
    varies on purpose (``"sensor"`` or ``"embodiment"``): each of its settings is one target
    value, every setting runs the same seeds (so the transfer gap pairs episode by episode), and
    its work items tell the agent that running a model outside its training value is the point
    (:attr:`WorkItem.transfer`).
    """

    name: str
    version: int
    rules: tuple[Rule, ...]
    default_tasks: tuple[str, ...]
    description: str = ""
    settings: tuple[str, ...] = SETTINGS
    transfer: str | None = None

    def __post_init__(self):
        for r in self.rules:
            if r.setting not in self.settings:
                raise unknown_name("setting", r.setting, self.settings)
        if self.transfer not in (None, *TRANSFER_FIELDS):
            raise unknown_name("transfer", self.transfer, TRANSFER_FIELDS)

    def content(self) -> dict[str, Any]:
        """What the hash covers: everything that decides the work list."""
        content = {
            "name": self.name,
            "version": self.version,
            "rules": [r.to_dict() for r in self.rules],
            "default_tasks": list(self.default_tasks),
            "seed_scheme": SEED_SCHEME,
            "seed_range": list(EVAL_SEED_RANGE),
        }
        # Absent at their defaults, so the O/G/P protocols keep the hashes they always had.
        if self.settings != SETTINGS:
            content["settings"] = list(self.settings)
        if self.transfer is not None:
            content["transfer"] = self.transfer
        return content

    def canonical_json(self) -> str:
        return json.dumps(self.content(), sort_keys=True, separators=(",", ":"), allow_nan=False)

    @property
    def hash(self) -> str:
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()

    def to_dict(self) -> dict[str, Any]:
        return {**self.content(), "description": self.description, "hash": self.hash}

    @property
    def tasks(self) -> tuple[str, ...]:
        seen: list[str] = []
        for r in self.rules:
            seen.extend(t for t in r.tasks if t not in seen)
        return tuple(seen)

    def settings_of(self, task: str) -> tuple[str, ...]:
        found = {r.setting for r in self.rules if task in r.tasks}
        return tuple(s for s in self.settings if s in found)

    def columns(self, tasks=None) -> list[tuple[str, str]]:
        """Table columns: the paper's order first, then any other (task, setting) of ``tasks``."""
        tasks = tuple(tasks) if tasks is not None else self.default_tasks
        cols = [c for c in PAPER_COLUMNS if c[0] in tasks and c[1] in self.settings_of(c[0])]
        for t in tasks:
            for s in self.settings_of(t):
                if (t, s) not in cols:
                    cols.append((t, s))
        return cols


def _vertical(after_contact_steps: int = P_AFTER_CONTACT_STEPS) -> dict[str, Any]:
    return {
        "kind": "vertical_displacement",
        "distance_m": P_DISTANCE_M,
        "after_contact_steps": after_contact_steps,
        "duration_s": P_DURATION_S,
    }


HEIGHT_TASKS = ("wipe", "peel", "assembly", "adjust")
P_TASKS = ("wipe", "peel", "cut", "assembly")


def _preset(name: str, version: int, trials: int, description: str) -> Protocol:
    """The paper's settings with ``trials`` per object and variant (None: the paper's counts)."""
    o, g_height, g_tool, p = (10, 5, 10, 10) if trials is None else (trials,) * 4
    rules = (
        Rule("O", FAMILIES, o),
        Rule("G", HEIGHT_TASKS, g_height, variants=HEIGHT_VARIANTS),
        Rule("G", ("cut",), g_tool, variants=(SMALL_KNIFE,)),
        Rule("P", P_TASKS, p, objects="first", perturbation=_vertical()),
        Rule("O", DEV_TASKS, o),
    )
    return Protocol(name, version, rules, FAMILIES, description)


PROTOCOLS: dict[str, Protocol] = {
    "paper": _preset(
        "paper",
        1,
        None,
        "the paper's O/G/P protocol: O 10 per object, G 5 per "
        "object and height (cut: 10 with the small knife), P 10 on one object",
    ),
    "full": _preset("full", 1, 50, "the paper's settings with 50 trials per object and variant"),
    "quick": _preset("quick", 1, 2, "the paper's settings with 2 trials per object and variant"),
    "ci": Protocol(
        "ci",
        1,
        (
            Rule("O", FAMILIES, 1, objects="first"),
            Rule("G", HEIGHT_TASKS, 1, objects="first", variants=HEIGHT_VARIANTS[:1]),
            Rule("G", ("cut",), 1, objects="first", variants=(SMALL_KNIFE,)),
            Rule("P", P_TASKS, 1, objects="first", perturbation=_vertical()),
            Rule("O", DEV_TASKS, 1),
        ),
        FAMILIES + DEV_TASKS,
        "CI regression: 1 trial per cell, the first object and first variant of each cell, plus "
        "the probe's three indenters",
    ),
}


def _transfer(name: str, field_name: str, targets: tuple[str, ...], description: str) -> Protocol:
    """O-setting trials on every family (and the probe) once per target value of ``field_name``."""
    rules = tuple(
        Rule(t, tasks, TRANSFER_TRIALS, variants=(Variant(t, {field_name: t}),))
        for tasks in (FAMILIES, DEV_TASKS)
        for t in targets
    )
    return Protocol(name, 1, rules, FAMILIES, description, targets, field_name)


PROTOCOLS["transfer-sensor"] = _transfer(
    "transfer-sensor",
    "sensor",
    SENSORS,
    f"cross-sensor transfer: every evaluation object {TRANSFER_TRIALS} times with each sensor "
    "(xense, the standard sets' sensor, is the in-domain reference); the same seeds per sensor",
)
PROTOCOLS["transfer-embodiment"] = _transfer(
    "transfer-embodiment",
    "embodiment",
    EMBODIMENTS,
    f"cross-embodiment transfer: every evaluation object {TRANSFER_TRIALS} times on the xarm7 "
    "and on the handheld tacumi; a model trained on one is in-domain there and transferred on "
    "the other; the same seeds per embodiment",
)


def protocol_from_dict(d: dict[str, Any]) -> Protocol:
    """A protocol from its JSON content (:meth:`Protocol.content`; ``description`` optional)."""
    rules = tuple(
        Rule(
            setting=r["setting"],
            tasks=tuple(r["tasks"]),
            trials=int(r["trials"]),
            objects=r.get("objects", "eval"),
            variants=tuple(
                Variant(v["label"], dict(v.get("kwargs", {})))
                for v in r.get("variants", [DEFAULT_VARIANT.to_dict()])
            ),
            perturbation=r.get("perturbation"),
            direction=r.get("direction", "alternate"),
        )
        for r in d["rules"]
    )
    if d["name"] in PROTOCOLS:
        raise ValueError(
            f"protocol file names itself {d['name']!r}, a built-in protocol: seeds derive from the "
            f"name, so choose another"
        )
    return Protocol(
        d["name"],
        int(d["version"]),
        rules,
        tuple(d["default_tasks"]),
        d.get("description", ""),
        tuple(d.get("settings", SETTINGS)),
        d.get("transfer"),
    )


def get_protocol(name: str | Protocol) -> Protocol:
    """A built-in protocol by name, or one defined as data in a JSON file (a path ending .json)."""
    if isinstance(name, Protocol):
        return name
    if name.endswith(".json"):
        from pathlib import Path

        return protocol_from_dict(json.loads(Path(name).read_text()))
    if name not in PROTOCOLS:
        err = unknown_name("protocol", name, PROTOCOLS)
        raise type(err)(f"{err}, or a protocol file PATH.json")
    return PROTOCOLS[name]


# -- work lists ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class WorkItem:
    """One episode to run: a pure description (env, kwargs, seed, perturbations)."""

    key: str
    protocol: str
    env_id: str
    task: str
    setting: str
    object: str
    variant: str
    trial: int
    seed: int
    env_kwargs: dict[str, Any]
    perturbations: tuple[dict[str, Any], ...] = ()
    # Training-context fields this episode varies on purpose (a transfer protocol's ``transfer``):
    # the runner tells the agent (``EpisodeSpec.extra["transfer"]``) so a learned agent runs its
    # model outside its training value instead of refusing.
    transfer: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["perturbations"] = [dict(p) for p in self.perturbations]
        if not self.transfer:
            del d["transfer"]  # absent by default, so other protocols' work-list hashes stay
        else:
            d["transfer"] = list(self.transfer)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> WorkItem:
        names = {f.name for f in dataclasses.fields(cls)}
        d = {k: v for k, v in d.items() if k in names}
        d["perturbations"] = tuple(dict(p) for p in d.get("perturbations", ()))
        d["env_kwargs"] = dict(d["env_kwargs"])
        d["transfer"] = tuple(d.get("transfer", ()))
        return cls(**d)

    @property
    def cell(self) -> tuple[str, str]:
        return self.task, self.setting


@dataclass
class WorkList:
    protocol: Protocol
    tasks: tuple[str, ...]
    settings: tuple[str, ...]
    items: list[WorkItem]
    notes: dict[tuple[str, str], str]
    overrides: dict[str, Any] = field(default_factory=dict)

    @property
    def columns(self) -> list[tuple[str, str]]:
        return [c for c in self.protocol.columns(self.tasks) if c[1] in self.settings]

    @property
    def hash(self) -> str:
        blob = json.dumps([i.to_dict() for i in self.items], sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()

    def describe(self) -> dict[str, Any]:
        return {
            "protocol": self.protocol.name,
            "tasks": list(self.tasks),
            "settings": list(self.settings),
            "overrides": dict(self.overrides),
            "items": len(self.items),
            "work_list_hash": self.hash,
            "notes": {f"{t}/{s}": n for (t, s), n in self.notes.items()},
        }


def object_kwarg(task_cls) -> str | None:
    """The Config field that selects a task's object (``object``; the probe's ``indenter``)."""
    fields = {f.name: f for f in dataclasses.fields(task_cls.Config)}
    explicit = getattr(task_cls, "object_kwarg", None)
    if explicit in fields:
        return explicit
    if "object" in fields:
        return "object"
    names = set(task_cls.objects) | set(task_cls.eval_objects)
    for name, f in fields.items():
        if isinstance(f.default, str) and f.default in names:
            return name
    return None


def parse_list(value: str | list[str] | tuple[str, ...] | None) -> tuple[str, ...] | None:
    if value is None:
        return None
    if isinstance(value, str):
        value = [v for v in value.replace(" ", "").split(",") if v]
    return tuple(value)


def build_work_list(
    protocol: str | Protocol,
    tasks=None,
    settings=None,
    overrides: dict[str, Any] | None = None,
    registry: dict[str, type] | None = None,
) -> WorkList:
    """Expands a protocol into episodes for the installed tasks.

    ``tasks`` / ``settings`` restrict it (comma-separated strings or sequences); ``overrides`` are
    env kwargs applied to every item (e.g. ``max_episode_steps`` for smoke runs); ``registry``
    defaults to the task registry (tests pass their own).
    """
    proto = get_protocol(protocol)
    if registry is None:
        from vtbench.core.registry import TASKS, discover_tasks

        if not TASKS:
            discover_tasks()
        registry = TASKS
    tasks = parse_list(tasks) or proto.default_tasks
    settings = parse_list(settings) or proto.settings
    for t in tasks:
        if t not in proto.tasks:
            raise unknown_name("task", t, proto.tasks)
    for s in settings:
        if s not in proto.settings:
            raise unknown_name("setting", s, proto.settings)
    transfer = (proto.transfer,) if proto.transfer else ()
    overrides = dict(overrides or {})
    items: list[WorkItem] = []
    notes: dict[tuple[str, str], str] = {}
    for task in tasks:
        task_settings = [s for s in proto.settings_of(task) if s in settings]
        cls = registry.get(task)
        if cls is None:
            for s in task_settings:
                notes[(task, s)] = NOT_INSTALLED
            continue
        for rule in proto.rules:
            if task not in rule.tasks or rule.setting not in settings:
                continue
            note = _rule_problem(cls, rule)
            if note:
                notes[(task, rule.setting)] = note
                continue
            objects = list(cls.eval_objects) if rule.objects == "eval" else [cls.eval_objects[0]]
            okw = object_kwarg(cls)
            for obj in objects:
                for trial in range(rule.trials * len(rule.variants)):
                    variant = rule.variants[trial // rule.trials]
                    seed_setting = TRANSFER_SEED_SETTING if transfer else rule.setting
                    seed = derive_seed(proto.name, task, seed_setting, obj, trial)
                    kwargs = {okw: obj, **variant.kwargs, **overrides}
                    items.append(
                        WorkItem(
                            key=f"{cls.env_id()}/{rule.setting}/{obj}/{variant.label}/{trial}",
                            protocol=proto.name,
                            env_id=cls.env_id(),
                            task=task,
                            setting=rule.setting,
                            object=obj,
                            variant=variant.label,
                            trial=trial,
                            seed=seed,
                            env_kwargs=kwargs,
                            perturbations=tuple(rule.perturbations_for(trial)),
                            transfer=transfer,
                        )
                    )
    return WorkList(proto, tuple(tasks), tuple(settings), items, notes, overrides)


def _env_kwargs() -> set[str]:
    """The kwargs every VT env takes besides its task's (``sensor``, ``embodiment``, ...)."""
    import inspect

    from vtbench.core.env import VTEnv

    params = inspect.signature(VTEnv.__init__).parameters
    return {n for n, p in params.items() if p.kind != p.VAR_KEYWORD} - {"self", "task"}


def _rule_problem(cls, rule: Rule) -> str:
    """Why a task cannot run a rule (an 'n/a' note for the table), or '' if it can."""
    if not cls.eval_objects:
        return "n/a: task defines no evaluation objects"
    if object_kwarg(cls) is None:
        return "n/a: task has no object kwarg"
    fields = {f.name for f in dataclasses.fields(cls.Config)} | _env_kwargs()
    for v in rule.variants:
        missing = sorted(set(v.kwargs) - fields)
        if missing:
            return f"n/a: {cls.env_id()} has no {', '.join(repr(m) for m in missing)} kwarg"
    if rule.perturbation and rule.perturbation.get("kind") == "vertical_displacement":
        if not getattr(cls, "perturbation_body", None):
            return "n/a: task names no perturbation body"
    return ""
