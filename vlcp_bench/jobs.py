"""What a sweep runs: the episode jobs of a suite x K values x episodes, validated up front."""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass

from tasks import FAMILIES, TaskSpec, all_tasks
from vlcp_gym.errors import VLCPError
from vlcp_gym.registration import HORIZON
from vlcp_gym.task_lookup import UnknownTaskError, resolve_task

SUITES = ("vlcp57", "libero130", "all", *FAMILIES)
"""``vlcp57``: the paper's sweep; ``libero130``: every LIBERO task (all seven families, 130
tasks); ``all``: every task of the suite (today the same 130); or one family."""


class BenchArgumentError(VLCPError, ValueError):
    """A sweep argument that cannot be run; the message says what to pass instead."""


TRANSPORT_OPTIONS = frozenset(
    {
        "api_base",
        "base_url",
        "api_key",
        "api_version",
        "organization",
        "timeout",
        "retries",
        "backoff_s",
        "backoff_max_s",
        "num_retries",
        "max_retries",
        "extra_headers",
        "headers",
        "response_timeout",
        "vertex_credentials",
        "vertex_project",
        "vertex_location",
        "aws_access_key_id",
        "aws_secret_access_key",
        "aws_session_token",
        "aws_region_name",
    }
)
"""Model options that change how a call travels, never its outcome: not part of a condition."""
_CREDENTIAL = re.compile(r"(api_?key|secret|password|credential|authorization|cookie|access_token)", re.IGNORECASE)
PROTOCOLS = ("paper", "full")
PERCEPTIONS = ("privileged", "noisy", "vision", "vision+masks")


@dataclass(frozen=True)
class Condition:
    """Every knob that can change an outcome; its :attr:`key` groups results and resumes sweeps.

    Transport settings (endpoint, keys, timeouts, retries: :data:`TRANSPORT_OPTIONS`) are
    not part of it, so a rerun against another endpoint resumes the same sweep.
    """

    model: str
    K: int
    protocol: str = "paper"
    perception: str = "privileged"
    H: int = 20
    skills: str = "reset"
    reframe: bool = False
    image_size: str = ""
    """``"WxH"`` of the prompt's images; empty: the env's own size."""
    options: str = ""
    """Outcome-changing model options (``error_rate``, ``seed``, ``temperature``...), canonical JSON."""

    @property
    def key(self) -> str:
        parts = [
            self.model,
            f"protocol={self.protocol}",
            f"perception={self.perception}",
            f"K={self.K}",
            f"H={self.H}",
            f"skills={self.skills}",
            f"reframe={int(self.reframe)}",
        ]
        if self.image_size:
            parts.append(f"image={self.image_size}")
        if self.options:
            parts.append(self.options)
        return "|".join(parts)

    def to_dict(self) -> dict:
        return asdict(self)


def condition_label(condition: dict, varying: set[str], horizon: int = HORIZON) -> str:
    """The model and K, plus every field that differs between the conditions of one summary."""
    k = "K=T" if int(condition["K"]) >= horizon else f"K={condition['K']}"
    parts = [condition["model"], k]
    for name in ("protocol", "perception", "H", "skills", "reframe", "image_size", "options"):
        if name in varying and name in condition:
            value = condition[name]
            parts.append(f"{name}={value}" if name != "options" else (value or "default options"))
    return " ".join(str(p) for p in parts)


@dataclass(frozen=True)
class EpisodeJob:
    """One episode: a task under one :class:`Condition` with one seed."""

    task: str
    family: str
    seed: int
    condition: Condition

    @property
    def key(self) -> str:
        return f"{self.condition.key}|{self.task}|seed={self.seed}"

    @property
    def slug(self) -> str:
        return slugify(self.key)

    def __getattr__(self, name: str):  # job.K, job.model...: the condition's fields
        if name != "condition" and name in Condition.__dataclass_fields__:
            return getattr(self.condition, name)
        raise AttributeError(name)

    def to_dict(self) -> dict:
        return {
            "task": self.task,
            "family": self.family,
            "seed": self.seed,
            **self.condition.to_dict(),
            "condition": self.condition.key,
        }


def slugify(key: str) -> str:
    """A file-system-safe name for an episode key (its log folder and report page)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", key)


def resolve_suite(suite: list[str]) -> list[TaskSpec]:
    """Tasks of ``vlcp57``, ``libero130``, ``all``, a family name, or explicit task ids (any mix)."""
    chosen: dict[str, TaskSpec] = {}
    for item in suite:
        if item == "vlcp57":
            specs = [t for t in all_tasks() if t.vlcp57]
        elif item in ("all", "libero130"):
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


def condition_options(llm_kwargs: dict) -> str:
    """``{"error_rate": 0.3, "api_key": ...}`` -> ``'{"error_rate":0.3}'``: every outcome-changing option."""
    kept = {k: v for k, v in llm_kwargs.items() if k not in TRANSPORT_OPTIONS and not _CREDENTIAL.search(k)}
    return json.dumps(kept, sort_keys=True, separators=(",", ":"), default=str) if kept else ""


def make_jobs(tasks: list[TaskSpec], conditions: list[Condition], episodes: int, seed: int) -> list[EpisodeJob]:
    """Every task under every condition, ``episodes`` seeds each (``seed``, ``seed + 1``...)."""
    if episodes < 1:
        raise BenchArgumentError(f"--episodes {episodes}: must be at least 1")
    if seed < 0:
        raise BenchArgumentError(f"--seed {seed}: must be 0 or more (episode i uses seed + i)")
    for c in conditions:
        if c.skills not in ("reset", "shared"):
            raise BenchArgumentError(f"--skills {c.skills!r}: use 'reset' (independent trials) or 'shared'")
        if c.protocol not in PROTOCOLS:
            raise BenchArgumentError(f"--protocol {c.protocol!r}: use one of {', '.join(PROTOCOLS)}")
        if c.perception not in PERCEPTIONS:
            raise BenchArgumentError(f"--perception {c.perception!r}: use one of {', '.join(PERCEPTIONS)}")
        if c.H < 0:
            raise BenchArgumentError(f"--H {c.H}: must be 0 or more")
    return [
        EpisodeJob(task.name, task.family, seed + i, c) for c in conditions for task in tasks for i in range(episodes)
    ]


def parse_image_size(value: str | None) -> str:
    """``"320x240"`` -> ``"320x240"`` (validated); ``None`` -> ``""`` (the env's size)."""
    if not value:
        return ""
    match = re.fullmatch(r"(\d+)x(\d+)", value.strip())
    if not match or not all(16 <= int(g) <= 2048 for g in match.groups()):
        raise BenchArgumentError(f"--image-size {value!r}: write WIDTHxHEIGHT, each 16..2048, e.g. 224x224")
    return f"{int(match.group(1))}x{int(match.group(2))}"
