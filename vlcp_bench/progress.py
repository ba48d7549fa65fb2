"""A rich progress bar for a sweep: ETA, successes, tokens, and the spend against the budget."""

from __future__ import annotations

from typing import Any

from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


class SweepProgress:
    """Context manager; ``update(row)`` after each finished episode, ``spend(control)`` after each model call.

    With a :class:`~vlcp_bench.runner.SweepControl`, the cost and the calls are the sweep's
    spend over every run in its output directory (``budget.json``), shown against
    ``--max-cost`` and ``--max-calls`` when those are set.
    """

    def __init__(self, total: int, done: int, rows: list[dict[str, Any]], control: Any = None):
        self._progress = Progress(
            TextColumn("[bold]episodes"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            TextColumn("{task.fields[stats]}"),
        )
        self._control = control
        self._successes = sum(bool(r.get("success")) for r in rows)
        self._tokens = sum(_tokens(r) for r in rows)
        self._cost = sum(_cost(r) for r in rows)
        self._task = self._progress.add_task("sweep", total=total, completed=done, stats=self._stats())

    def _stats(self) -> str:
        control = self._control
        if control is None:
            return f"✓ {self._successes}  tokens {self._tokens:,}  ${self._cost:.4f}"
        limits = control.limits
        cost = f"${control.cost:.4f}" + (f" of ${limits.max_cost:g}" if limits.max_cost is not None else "")
        calls = f"calls {control.calls:,}" + (f" of {limits.max_calls:,}" if limits.max_calls is not None else "")
        note = "  [yellow]budget reached" if control.budget_reason else ""
        note = "  [red]stopping" if control.stop_reason else note
        return f"✓ {self._successes}  tokens {self._tokens:,}  {cost}  {calls}{note}"

    def update(self, row: dict[str, Any]) -> None:
        self._successes += bool(row.get("success"))
        self._tokens += _tokens(row)
        self._cost += _cost(row)
        self._progress.update(self._task, advance=1, stats=self._stats())

    def spend(self, control: Any = None) -> None:
        """Show the spend now (the runner calls this whenever it changes)."""
        self._progress.update(self._task, stats=self._stats())

    def __enter__(self) -> SweepProgress:
        self._progress.start()
        return self

    def __exit__(self, *exc) -> None:
        self._progress.stop()


def _tokens(row: dict[str, Any]) -> int:
    usage = row.get("usage") or {}
    return int(usage.get("prompt_tokens", 0)) + int(usage.get("output_tokens", 0))


def _cost(row: dict[str, Any]) -> float:
    return float((row.get("usage") or {}).get("cost_usd") or 0.0)
