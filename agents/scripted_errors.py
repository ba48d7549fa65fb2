"""The scripted coder's error model: seeded grasp errors of the kinds the paper reports.

* ``short``: the fingers close about a centimetre above the object and lift empty;
* ``lateral``: the grasp point is shifted sideways by the object's half width plus
  1-2 cm, so the fingers clip or miss the object;
* ``slip``: the grip loosens while lifting (the fingers open to just wider than the
  object), so the object slips out of the hand.

Each draw is seeded by ``seed``, the task id, the step, the object and where it lies.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

ERROR_KINDS = ("short", "lateral", "slip")


@dataclass(frozen=True)
class ErrorModel:
    """Seeded grasp errors: ``rate`` per new grasp attempt, drawn among ``kinds``."""

    rate: float = 0.0
    kinds: tuple[str, ...] = ERROR_KINDS
    seed: int = 0

    def __post_init__(self):
        if not 0.0 <= self.rate <= 1.0:
            raise ValueError(f"error_rate must be in [0, 1]; got {self.rate}")
        unknown = set(self.kinds) - set(ERROR_KINDS)
        if unknown:
            raise ValueError(f"unknown error kinds {sorted(unknown)}; kinds: {ERROR_KINDS}")

    def draw(self, task_id: str, step: int, obj: str, salt: str = "") -> str | None:
        """The error of one grasp attempt (None: no error); ``salt`` varies it per episode."""
        keys = (task_id, obj, salt)
        rng = np.random.default_rng([self.seed, step, *(zlib.crc32(k.encode()) for k in keys)])
        return str(rng.choice(self.kinds)) if self.kinds and rng.random() < self.rate else None

    def lateral_shift(self, task_id: str, step: int, obj: str, salt: str, half_width: float) -> np.ndarray:
        """The sideways miss (m, world xy) of a ``lateral`` attempt: ``half_width`` plus 1-2 cm, in a
        direction drawn from the same keys as :meth:`draw` (the object, and where it lies in ``salt``)."""
        keys = (task_id, obj, salt)
        rng = np.random.default_rng([self.seed, step, 7, *(zlib.crc32(k.encode()) for k in keys)])
        angle = rng.uniform(0, 2 * np.pi)
        return (half_width + rng.uniform(0.01, 0.02)) * np.array([np.cos(angle), np.sin(angle)])


SCRIPTED_OPTIONS = ("error_rate", "error_kinds", "seed", "recover")
"""Keyword arguments of ``vlcp/scripted`` (everything else litellm passes is ignored)."""


def scripted_options(params: dict[str, Any]) -> tuple[ErrorModel, bool]:
    """The error model and ``recover`` flag of ``vlcp/scripted``'s keyword arguments.

    Raises ValueError (naming the option) for a value it cannot use.
    """
    kinds = params.get("error_kinds", ERROR_KINDS)
    if isinstance(kinds, str):
        kinds = [k.strip() for k in kinds.split(",") if k.strip()]
    if not isinstance(kinds, (list, tuple)) or not all(isinstance(k, str) for k in kinds):
        raise ValueError(f"error_kinds={kinds!r}: give a list of kinds among {list(ERROR_KINDS)}")
    try:
        rate, seed = float(params.get("error_rate", 0.0) or 0.0), params.get("seed", 0) or 0
        if isinstance(seed, float) and not seed.is_integer():
            raise ValueError
        seed = int(seed)
    except (TypeError, ValueError):
        raise ValueError(
            f"error_rate={params.get('error_rate')!r} / seed={params.get('seed')!r}: "
            "error_rate is a number in [0, 1], seed an integer >= 0"
        ) from None
    if seed < 0:
        raise ValueError(f"seed={seed}: must be an integer >= 0")
    recover = params.get("recover", True)
    if not isinstance(recover, bool):
        raise ValueError(f"recover={recover!r}: give true or false")
    return ErrorModel(rate=rate, kinds=tuple(kinds), seed=seed), recover
