"""Helpers shared by the tests: the processes under a pid, and the browser."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (children, their children...), read from ``/proc``."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def alive(pid: int) -> bool:
    """Whether ``pid`` exists and is not a zombie."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
"""Headless Chromium that neither phones home nor updates itself (add ``--user-data-dir``)."""


def chromium() -> str:
    """The Chromium binary, or skip: a browser is optional for a developer (scripts/setup.sh installs
    Debian's chromium, so under CI=true a missing one is a failure, not a skip)."""
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found is None:
        why = "no Chromium on PATH (scripts/setup.sh installs Debian's chromium: apt-get install chromium)"
        if os.environ.get("CI"):
            pytest.fail(why + "; under CI, scripts/setup.sh should have installed it")
        pytest.skip(why)
    return found
