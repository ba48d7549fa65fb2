"""The on-disk library of learned skills, shared by processes and episodes.

A learned skill is one module ``<root>/<name>.py``; the sandbox appends ``root`` to the
``skills`` package path, so control code imports it as ``from skills.<name> import fn``
beside the seed skills. Writes are atomic (temp file, then ``os.replace``) and happen
under a cross-process file lock; a write that fails its import check is reverted under
the same lock, so concurrent writers never leave a torn or broken file behind.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from filelock import FileLock

from skills_lib import SEED_SKILLS_DIR

MAX_LISTED = 12
"""Block B shows at most this many modules, newest first."""
SKILL_NAME = re.compile(r"^[a-z][a-z0-9]*(?:_[a-z0-9]+)*$")
LOCK_NAME = ".skills.lock"
LOCK_TIMEOUT_S = 30.0


class SkillNameError(ValueError):
    """A skill name that is not a plain snake_case module name, or clashes with a seed skill."""


def seed_skill_names() -> frozenset[str]:
    """Module names of the seed skills (``motion``, ``gripper``, ...)."""
    return frozenset(p.stem for p in SEED_SKILLS_DIR.glob("*.py") if p.stem != "__init__")


def validate_skill_name(name: str) -> str:
    """``name`` if it can be a learned skill module, else :class:`SkillNameError`."""
    if not SKILL_NAME.match(name):
        raise SkillNameError(
            f"skill name {name!r} is not snake_case (lowercase letters, digits and single underscores, "
            "starting with a letter); write the header as '# skills/<snake_case_name>.py'"
        )
    if name in seed_skill_names():
        raise SkillNameError(f"skill name {name!r} clashes with the seed skill skills.{name}; choose another name")
    return name


@dataclass(frozen=True)
class SkillWrite:
    """Outcome of one :meth:`SkillLibrary.write`: ``error`` is None when the skill was kept."""

    name: str
    path: Path
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


ImportCheck = Callable[[str], "str | None"]
"""Imports ``skills.<name>`` somewhere (the sandbox); returns an error text or None."""


class SkillLibrary:
    """Learned skill modules in one directory.

    Args:
        root: the library directory (created if missing).
    """

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root).expanduser().resolve()
        self.root.mkdir(parents=True, exist_ok=True)
        self._lock = FileLock(str(self.root / LOCK_NAME), timeout=LOCK_TIMEOUT_S)

    def __repr__(self) -> str:
        return f"SkillLibrary({str(self.root)!r})"

    def path_of(self, name: str) -> Path:
        return self.root / f"{validate_skill_name(name)}.py"

    def names(self) -> list[str]:
        """Every learned skill, newest first (by modification time, then name)."""
        files = [p for p in self.root.glob("*.py") if SKILL_NAME.match(p.stem)]
        stamped = []
        for p in files:
            try:
                stamped.append((p.stat().st_mtime_ns, p.stem))
            except FileNotFoundError:  # removed by another process meanwhile
                continue
        return [name for _, name in sorted(stamped, key=lambda s: (-s[0], s[1]))]

    def listing(self, limit: int = MAX_LISTED) -> list[tuple[str, str]]:
        """``(name, source)`` of the newest ``limit`` skills, for Block B."""
        out = []
        for name in self.names():
            try:
                out.append((name, self.path_of(name).read_text()))
            except FileNotFoundError:
                continue
            if len(out) == limit:
                break
        return out

    def read(self, name: str) -> str:
        path = self.path_of(name)
        if not path.exists():
            raise FileNotFoundError(f"no learned skill {name!r} in {self.root}; skills: {self.names()}")
        return path.read_text()

    def write(self, name: str, source: str, check: ImportCheck | None = None) -> SkillWrite:
        """Write skill ``name`` atomically, then import-check it; revert it if the check fails."""
        path = self.path_of(name)
        with self._lock:
            previous = path.read_text() if path.exists() else None
            self._replace(path, source)
            error = check(name) if check is not None else None
            if error is not None:
                if previous is None:
                    path.unlink(missing_ok=True)
                else:
                    self._replace(path, previous)
                return SkillWrite(name, path, f"skills/{name}.py was rejected and reverted: {error}")
        return SkillWrite(name, path)

    def reset(self) -> None:
        """Remove every learned skill (independent trials start from the seed skills only)."""
        with self._lock:
            for p in self.root.glob("*.py"):
                p.unlink(missing_ok=True)
            shutil.rmtree(self.root / "__pycache__", ignore_errors=True)

    def _replace(self, path: Path, text: str) -> None:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp", dir=self.root)
        try:
            with os.fdopen(fd, "w") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
