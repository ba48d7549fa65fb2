"""What a sweep runs: the episode jobs of a suite x K values x episodes, validated up front."""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass

from tasks import FAMILIES, TaskSpec, all_tasks
from vlcp_gym.registry import UnknownTaskError, resolve_task

HORIZON = 500
SUITES = ("vlcp57", "all", *FAMILIES)


class BenchArgumentError(ValueError):
    """A sweep argument that cannot be run; the message says what to pass instead."""


@dataclass(frozen=True)
class EpisodeJob:
    """One episode: a task under one condition (model, K) with one seed."""

    task: str
    family: str
    K: int
    seed: int
    model: str
    skills: str = "reset"
    reframe: bool = False
    options: str = ""
    """Model options that change the condition (``error_rate=0.3``), canonical text."""

    @property
    def key(self) -> str:
        flags = ",reframe" if self.reframe else ""
        options = f"|{self.options}" if self.options else ""
        return f"{self.model}|K={self.K}|{self.task}|seed={self.seed}|skills={self.skills}{flags}{options}"

    @property
    def slug(self) -> str:
        return slugify(self.key)

    def to_dict(self) -> dict:
        return asdict(self)


def slugify(key: str) -> str:
    """A file-system-safe name for an episode key (its log folder and report page)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", key)


def resolve_suite(suite: list[str]) -> list[TaskSpec]:
    """Tasks of ``vlcp57``, ``all``, a family name, or explicit task ids (any mix)."""
    chosen: dict[str, TaskSpec] = {}
    for item in suite:
        if item == "vlcp57":
            specs = [t for t in all_tasks() if t.vlcp57]
        elif item == "all":
            specs = list(all_tasks())
        elif item in FAMILIES:
            specs = [t for t in all_tasks() if t.family == item]
        else:
            try:
                specs = [resolve_task(item)]
            except UnknownTaskError as err:
                raise BenchArgumentError(f"--suite: {err}; or one of {', '.join(SUITES)}") from None
        chosen.update((t.name, t) for t in specs)
    if not chosen:
        raise BenchArgumentError(f"--suite selects no task; use one of {', '.join(SUITES)} or task ids")
    return list(chosen.values())


def parse_K(values: list[str], horizon: int = HORIZON) -> list[int]:
    """``["50", "T"]`` -> ``[50, 500]``: ``T`` is the horizon (the open-loop baseline)."""
    parsed = []
    for value in values:
        if value.strip().upper() == "T":
            parsed.append(horizon)
            continue
        try:
            k = int(value)
        except ValueError:
            raise BenchArgumentError(f"--K {value!r}: give a number of steps (1..{horizon}) or T") from None
        if not 1 <= k <= horizon:
            raise BenchArgumentError(f"--K {k}: must lie in 1..{horizon} (T = {horizon} is open loop)")
        parsed.append(k)
    return list(dict.fromkeys(parsed))


CONDITION_OPTIONS = ("error_rate", "error_kinds", "recover", "temperature", "top_p", "max_tokens")
"""litellm keyword arguments that make a different experimental condition (not api_base, keys...)."""


def condition_options(llm_kwargs: dict) -> str:
    """``{"error_rate": 0.3, "api_key": ...}`` -> ``"error_rate=0.3"``: part of every job key."""
    return ",".join(f"{k}={llm_kwargs[k]}" for k in sorted(llm_kwargs) if k in CONDITION_OPTIONS)


def make_jobs(tasks: list[TaskSpec], Ks: list[int], episodes: int, seed: int, model: str,
              skills: str = "reset", reframe: bool = False, options: str = "") -> list[EpisodeJob]:
    if episodes < 1:
        raise BenchArgumentError(f"--episodes {episodes}: must be at least 1")
    if skills not in ("reset", "shared"):
        raise BenchArgumentError(f"--skills {skills!r}: use 'reset' (independent trials) or 'shared'")
    return [
        EpisodeJob(task.name, task.family, k, seed + i, model, skills, reframe, options)
        for k in Ks
        for task in tasks
        for i in range(episodes)
    ]
