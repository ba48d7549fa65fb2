"""``results.jsonl``: one line per finished episode, appended atomically, read for resume.

A line is written with a single ``write`` on an ``O_APPEND`` descriptor under a file
lock, then fsynced, so concurrent writers never interleave and a killed run leaves at
most one torn final line. That torn tail is cut off (under the lock) before the next
append, and ignored when reading. An episode without a line is simply run again. Any
other line that is not a JSON row with a string ``key`` (bad UTF-8, NUL bytes, hand
edits) is skipped with a warning.

One sweep at a time owns an output directory: :func:`claim_out_dir` takes a lock on it
that the operating system releases when the process ends, however it ends.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from filelock import FileLock, Timeout

from vlcp_gym.errors import VLCPError

RESULTS_FILE = "results.jsonl"
OUT_LOCK_FILE = ".vlcp-bench.lock"
log = logging.getLogger(__name__)


class OutDirBusyError(VLCPError, RuntimeError):
    """Another run holds the output directory."""


def claim_out_dir(out_dir: Path) -> FileLock:
    """Lock ``out_dir`` for this process (keep the returned lock); :class:`OutDirBusyError` if another run has it.

    The lock is an ``flock`` on ``<out>/.vlcp-bench.lock``: it is never waited for, and the
    kernel drops it when the holder exits, even on SIGKILL.
    """
    lock = FileLock(str(Path(out_dir) / OUT_LOCK_FILE), timeout=0, thread_local=False)
    try:
        lock.acquire(timeout=0)
    except Timeout:
        raise OutDirBusyError(
            f"--out {out_dir}: another vlcp-bench run is using this directory (it holds {OUT_LOCK_FILE}); "
            "wait for it to finish or choose another --out"
        ) from None
    return lock


class ResultsStore:
    """The finished episodes of one output directory, keyed by ``row["key"]``."""

    def __init__(self, out_dir: Path):
        self.path = Path(out_dir) / RESULTS_FILE
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = FileLock(str(self.path) + ".lock")
        self._warned: set[int] = set()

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
        skipped: list[int] = []
        with open(self.path, "rb") as f:
            for number, raw in enumerate(f, 1):
                if not raw.endswith(b"\n"):
                    break  # torn tail of a killed writer
                row = None
                if b"\0" not in raw:
                    try:
                        row = json.loads(raw.decode("utf-8"))
                    except ValueError:  # bad UTF-8 or bad JSON
                        row = None
                if isinstance(row, dict) and isinstance(row.get("key"), str):
                    yield row
                elif raw.strip():
                    skipped.append(number)
        if skipped and skipped[0] not in self._warned:  # once per store and first bad line
            self._warned.add(skipped[0])
            log.warning(
                "%s: skipped %d line(s) that are not JSON result rows (line %s%s); their episodes count as not run",
                self.path,
                len(skipped),
                skipped[0],
                f" and {len(skipped) - 1} more" if len(skipped) > 1 else "",
            )
