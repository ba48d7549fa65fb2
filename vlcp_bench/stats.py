"""Small statistics used by the summary: Wilson intervals, medians and means."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from statistics import mean, median

Z95 = 1.959963984540054


@dataclass(frozen=True)
class Rate:
    """A success rate with its Wilson 95% interval (fractions in [0, 1])."""

    n: int
    successes: int
    rate: float
    ci_low: float
    ci_high: float

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Rate:
        """The rate of a :meth:`to_dict` form (as ``summary.json`` holds it)."""
        return cls(int(d["n"]), int(d["successes"]), float(d["rate"]), float(d["ci_low"]), float(d["ci_high"]))

    def __str__(self) -> str:
        """``35.1% [24.0, 48.1] (20/57)``; ``—`` for no episodes: how every table writes a rate."""
        if self.n == 0:
            return "—"
        return f"{100 * self.rate:.1f}% [{100 * self.ci_low:.1f}, {100 * self.ci_high:.1f}] ({self.successes}/{self.n})"


def wilson(successes: int, n: int, z: float = Z95) -> Rate:
    """Wilson score interval: 20/57 -> 35.1% [24.0, 48.1], as in the paper."""
    if not 0 <= successes <= n:
        raise ValueError(f"successes={successes} must lie in [0, n={n}]")
    if n == 0:
        return Rate(0, 0, 0.0, 0.0, 0.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return Rate(n, successes, p, max(0.0, centre - half), min(1.0, centre + half))


def describe(values: list[float]) -> dict:
    """``{"n", "median", "mean"}`` of ``values`` (``None`` for an empty list)."""
    if not values:
        return {"n": 0, "median": None, "mean": None}
    return {"n": len(values), "median": float(median(values)), "mean": float(mean(values))}
