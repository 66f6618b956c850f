"""The one table of tasks: ``register_task``, ``make_task``, ``list_tasks``.

Registering a task also registers its Gymnasium id (single env + JAX vector env as ``vector_entry_point``), for a
navigation task the Gymnasium id of its goal-conditioned view (``Name-vN`` -> ``NameGoal-vN``, a gymnasium-robotics
``GoalEnv``: ``cacto_envs.goal``) and, once the Brax adapter has been imported, its Brax environment name -- so a
third party writes one Task class and one ``register_task`` call and gets every view of it. The goal views are
Gymnasium ids only: ``list_tasks()`` and ``make_task`` know the tasks, not their views.
"""

from __future__ import annotations

import dataclasses
import difflib
import sys
from collections.abc import Callable
from typing import Any

import gymnasium

from cacto_envs import goal
from cacto_envs.task import Task

TaskFactory = Callable[..., Task]


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    """One row of the registry.

    Attributes:
      id: the Gymnasium id (``Name-vN``).
      factory: a callable returning the Task; keyword arguments of ``make_task`` / ``gym.make`` that are not
        env options are passed to it (e.g. ``horizon=50``).
      goal_id: the Gymnasium id of the task's goal-conditioned view (``cacto_envs.goal.goal_view_id``), or None
        for a task without one (not a navigation task, or an id not of the form ``Name-vN``).
    """

    id: str
    factory: TaskFactory
    goal_id: str | None = None


_TASKS: dict[str, TaskSpec] = {}

_GYM_ENTRY_POINT = "cacto_envs.adapters.gymnasium:CactoEnv"
_GYM_VECTOR_ENTRY_POINT = "cacto_envs.adapters.gymnasium:CactoVectorEnv"
_GYM_GOAL_ENTRY_POINT = "cacto_envs.adapters.goal_env:CactoGoalEnv"


def register_task(task_or_factory: Task | TaskFactory, *, id: str | None = None, override: bool = False) -> TaskSpec:
    """Register a task under its id (and with Gymnasium, and with Brax once its adapter is loaded).

    Args:
      task_or_factory: a Task instance, a Task subclass, or any callable returning a Task.
      id: the id; defaults to the task's own ``id`` field.
      override: allow replacing an existing registration (otherwise a duplicate id is a ValueError).

    Returns:
      The TaskSpec stored in the registry.
    """
    if isinstance(task_or_factory, Task):
        instance = task_or_factory
        factory: TaskFactory = lambda **kw: dataclasses.replace(instance, **kw) if kw else instance  # noqa: E731
    elif callable(task_or_factory):
        factory = task_or_factory
        instance = factory()
        if not isinstance(instance, Task):
            raise TypeError(f"the factory returned {type(instance).__name__}, not a cacto_envs.Task")
    else:
        raise TypeError(f"register_task needs a Task or a callable returning one, got {task_or_factory!r}")
    task_id = id or instance.id
    if id is not None and instance.id != id:
        raise ValueError(f"the id {id!r} differs from the task's own id {instance.id!r}")
    if task_id in _TASKS and not override:
        raise ValueError(f"task {task_id!r} is already registered (pass override=True to replace it)")
    goal_id = None
    if goal.is_goal_task(instance):
        try:
            goal_id = goal.goal_view_id(task_id)
        except ValueError:  # an id without a version: no goal view
            goal_id = None
    old = _TASKS.get(task_id)
    if old is not None and old.goal_id is not None and old.goal_id in gymnasium.registry:
        del gymnasium.registry[old.goal_id]
    spec = TaskSpec(id=task_id, factory=factory, goal_id=goal_id)
    _TASKS[task_id] = spec
    if task_id in gymnasium.registry:
        del gymnasium.registry[task_id]
    gymnasium.register(
        id=task_id,
        entry_point=_GYM_ENTRY_POINT,
        vector_entry_point=_GYM_VECTOR_ENTRY_POINT,
        kwargs={"task_id": task_id},
    )
    if goal_id is not None:
        if goal_id in gymnasium.registry:
            del gymnasium.registry[goal_id]
        gymnasium.register(id=goal_id, entry_point=_GYM_GOAL_ENTRY_POINT, kwargs={"task_id": task_id})
    if "cacto_envs.adapters.brax" in sys.modules:  # keep Brax's table in step once it is in use
        sys.modules["cacto_envs.adapters.brax"].register_with_brax(task_id)
    return spec


def _unknown(task_id: str) -> Exception:
    close = difflib.get_close_matches(task_id, list(_TASKS), n=3, cutoff=0.5)
    hint = f" Did you mean: {', '.join(close)}?" if close else ""
    return gymnasium.error.NameNotFound(
        f"Task {task_id!r} is not a registered cacto task.{hint} Registered: {', '.join(sorted(_TASKS))}"
    )


def task_spec(task_id: str) -> TaskSpec:
    """The registry row of ``task_id``; an unknown id raises ``gymnasium.error.NameNotFound`` with close ids."""
    if not isinstance(task_id, str):
        raise TypeError(f"a task id is a string, got {type(task_id).__name__}")
    try:
        return _TASKS[task_id]
    except KeyError:
        raise _unknown(task_id) from None


def make_task(task_id: str, **kwargs: Any) -> Task:
    """The Task registered under ``task_id``; ``kwargs`` go to its factory (e.g. ``horizon=50``)."""
    return task_spec(task_id).factory(**kwargs)


def list_tasks() -> list[str]:
    """The ids of all registered tasks, sorted."""
    return sorted(_TASKS)


def list_goal_views() -> list[str]:
    """The Gymnasium ids of the registered tasks' goal-conditioned views (``TaskSpec.goal_id``), sorted."""
    return sorted(spec.goal_id for spec in _TASKS.values() if spec.goal_id is not None)
