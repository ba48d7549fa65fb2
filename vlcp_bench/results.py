"""``results.jsonl``: one line per finished episode, appended atomically, read for resume.

A line is written with a single ``write`` on an ``O_APPEND`` descriptor under a file
lock, then fsynced, so concurrent writers never interleave and a killed run leaves at
most one torn final line. That torn tail is cut off (under the lock) before the next
append, and ignored when reading. An episode without a line is simply run again.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Iterator

from filelock import FileLock

RESULTS_FILE = "results.jsonl"


class ResultsStore:
    """The finished episodes of one output directory, keyed by ``row["key"]``."""

    def __init__(self, out_dir: Path):
        self.path = Path(out_dir) / RESULTS_FILE
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = FileLock(str(self.path) + ".lock")

    def rows(self) -> list[dict[str, Any]]:
        """Every complete row, first occurrence of each key (a duplicate cannot win)."""
        seen: dict[str, dict[str, Any]] = {}
        for row in self._parse():
            seen.setdefault(row["key"], row)
        return list(seen.values())

    def done_keys(self) -> set[str]:
        return {row["key"] for row in self.rows()}

    def append(self, row: dict[str, Any]) -> None:
        if "key" not in row:
            raise ValueError("a result row needs a 'key'")
        line = (json.dumps(row, sort_keys=True) + "\n").encode()
        with self._lock:
            self._cut_torn_tail()
            fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            try:
                os.write(fd, line)
                os.fsync(fd)
            finally:
                os.close(fd)

    def _cut_torn_tail(self) -> None:
        if not self.path.exists() or self.path.stat().st_size == 0:
            return
        with open(self.path, "rb+") as f:
            f.seek(-1, os.SEEK_END)
            if f.read(1) == b"\n":
                return
            f.seek(0)
            data = f.read()
            f.truncate(data.rfind(b"\n") + 1)

    def _parse(self) -> Iterator[dict[str, Any]]:
        if not self.path.exists():
            return
        with open(self.path, "rb") as f:
            for raw in f:
                if not raw.endswith(b"\n"):
                    break  # torn tail of a killed writer
                try:
                    row = json.loads(raw)
                except json.JSONDecodeError:
                    continue
                if isinstance(row, dict) and "key" in row:
                    yield row
