"""Task lookup by LIBERO name or short alias, with close-match suggestions."""

from __future__ import annotations

import difflib
import re

from tasks import FAMILIES, TaskSpec, all_tasks
from vlcp_gym.errors import VLCPError

_PICK_AND_PLACE = re.compile(r"^pick up (?P<what>.+) and place it in (?P<where>.+)$")


class UnknownTaskError(VLCPError, KeyError):
    """A task id that no family has; the message lists the closest ids."""

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0])


def tasks_of(family: str | None = None) -> tuple[TaskSpec, ...]:
    if family is not None and family not in FAMILIES:
        raise UnknownTaskError(f"{family!r} is not a task family; families: {', '.join(FAMILIES)}")
    return tuple(t for t in all_tasks() if family is None or t.family == family)


def resolve_task(task: str | TaskSpec | None, family: str | None = None) -> TaskSpec:
    """The :class:`TaskSpec` named ``task`` (LIBERO name or alias) in ``family``.

    ``None`` gives the family's first task.
    """
    candidates = tasks_of(family)
    if isinstance(task, TaskSpec):
        return task
    if task is None:
        if family is None:
            raise UnknownTaskError("no task given; pass task=<id> (see vlcp_gym.list_tasks())")
        return candidates[0]
    for spec in candidates:
        if task in (spec.name, spec.alias):
            return spec
    names = [n for spec in candidates for n in dict.fromkeys((spec.alias, spec.name))]
    close = difflib.get_close_matches(task, names, n=3, cutoff=0.5)
    where = f"VLCP/{family}-v0" if family else "any family"
    hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else "; see vlcp_gym.list_tasks()"
    raise UnknownTaskError(f"{task!r} is not a task of {where}{hint}")


def task_env_id(task: TaskSpec) -> str:
    """The Gymnasium id registered for one task: ``VLCP/<LIBERO name>-v0``."""
    return f"VLCP/{task.name}-v0"


def reframed_instruction(task: TaskSpec) -> str:
    """The paper's reframed phrasing of an Object Picks instruction.

    ``"pick up the ketchup and place it in the basket"`` -> ``"put the ketchup in the basket"``.
    """
    match = _PICK_AND_PLACE.match(task.instruction)
    if task.family != "ObjectPicks" or match is None:
        raise ValueError(
            f"instruction reframing applies to the Object Picks tasks ('pick up X and place it in the "
            f"basket'); task {task.name!r} of {task.family} says {task.instruction!r}: pass instruction= instead"
        )
    return f"put {match['what']} in {match['where']}"
