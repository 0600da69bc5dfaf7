"""Task discovery and Gymnasium registration.

A task is one folder under ``tasks/`` (installed as ``vtbench.tasks.<folder>``) whose ``task.py``
defines a ``Task`` subclass decorated with :func:`register_task`. ``import vtbench`` imports every
such module and registers ``VT-<Name>-v<version>`` with Gymnasium; adding a folder edits nothing else.
``tasks/probe`` is the copy-me template (task, expert, README; the top-level README's "Adding a
task" walks through it). Folders starting with ``_`` are skipped.
"""

from __future__ import annotations

import importlib
import importlib.util
import pkgutil
import warnings

import gymnasium as gym

from vtbench.core.errors import unknown_name

TASKS: dict[str, type] = {}
BROKEN: dict[str, BaseException] = {}  # task folders whose module failed to import

ENTRY_POINT = "vtbench.core.env:VTEnv"


def register_task(cls):
    """Class decorator: adds a Task subclass to the registry and registers its Gymnasium id."""
    if cls.name in TASKS and TASKS[cls.name] is not cls:
        raise ValueError(f"task name {cls.name!r} is registered twice")
    TASKS[cls.name] = cls
    env_id = cls.env_id()
    if env_id not in gym.registry:
        gym.register(
            id=env_id,
            entry_point=ENTRY_POINT,
            kwargs={"task": cls.name},
            max_episode_steps=cls.max_episode_steps,  # gym.make's TimeLimit truncates
            disable_env_checker=True,
        )
    return cls


def discover_tasks() -> dict[str, type]:
    """Imports every ``vtbench.tasks.<folder>.task`` module once.

    A folder without ``task.py`` is not a task. A task module that fails to import is reported
    with a warning and skipped, so one broken task does not take the others down; asking for it by
    name (``get_task``) re-raises its error.
    """
    import vtbench.tasks as pkg

    for info in pkgutil.iter_modules(pkg.__path__):
        if not info.ispkg or info.name.startswith("_"):
            continue
        module = f"vtbench.tasks.{info.name}.task"
        if importlib.util.find_spec(module) is None:
            continue
        try:
            importlib.import_module(module)
        except Exception as exc:  # reported, and re-raised by get_task(name)
            BROKEN[info.name] = exc
            warnings.warn(f"task folder {info.name!r} failed to import: {exc!r}", stacklevel=2)
    return TASKS


def get_task(name: str) -> type:
    if not TASKS:
        discover_tasks()
    if name not in TASKS:
        if name in BROKEN:
            raise ImportError(f"task {name!r} failed to import") from BROKEN[name]
        raise unknown_name("task", name, TASKS)
    return TASKS[name]


def task_for_env_id(env_id: str) -> type:
    """The registered task class whose env id is ``env_id``."""
    if not TASKS:
        discover_tasks()
    for cls in TASKS.values():
        if cls.env_id() == env_id:
            return cls
    raise ValueError(f"no registered task has env id {env_id!r}")


def env_ids() -> list[str]:
    if not TASKS:
        discover_tasks()
    return sorted(cls.env_id() for cls in TASKS.values())
