"""A rich progress bar for a sweep: ETA, successes, tokens and cost so far."""

from __future__ import annotations

from typing import Any

from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


class SweepProgress:
    """Context manager; ``update(row)`` after each finished episode."""

    def __init__(self, total: int, done: int, rows: list[dict[str, Any]]):
        self._progress = Progress(
            TextColumn("[bold]episodes"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
            TextColumn("ETA"), TimeRemainingColumn(), TextColumn("{task.fields[stats]}"),
        )
        self._successes = sum(bool(r.get("success")) for r in rows)
        self._tokens = sum(_tokens(r) for r in rows)
        self._cost = sum(_cost(r) for r in rows)
        self._task = self._progress.add_task("sweep", total=total, completed=done, stats=self._stats())

    def _stats(self) -> str:
        return f"✓ {self._successes}  tokens {self._tokens:,}  ${self._cost:.4f}"

    def update(self, row: dict[str, Any]) -> None:
        self._successes += bool(row.get("success"))
        self._tokens += _tokens(row)
        self._cost += _cost(row)
        self._progress.update(self._task, advance=1, stats=self._stats())

    def __enter__(self) -> "SweepProgress":
        self._progress.start()
        return self

    def __exit__(self, *exc) -> None:
        self._progress.stop()


def _tokens(row: dict[str, Any]) -> int:
    usage = row.get("usage") or {}
    return int(usage.get("prompt_tokens", 0)) + int(usage.get("output_tokens", 0))


def _cost(row: dict[str, Any]) -> float:
    return float((row.get("usage") or {}).get("cost_usd") or 0.0)
