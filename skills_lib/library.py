"""The on-disk library of learned skills, shared by processes and episodes.

A learned skill is one module ``<root>/<name>.py``; the sandbox appends ``root`` to the
``skills`` package path (read-only in the worker), so control code imports it as
``from skills.<name> import fn`` beside the seed skills. Only the parent process writes
here. A new skill is first written to a private staging directory
(``<root>/.staging/<unique>/``) and import-checked there; only a skill that passes is
moved into ``root`` (one atomic ``os.replace`` under a cross-process file lock), so no
process, and no Block B, ever sees an unchecked or broken skill. A lock that cannot be
had in time is a skill error (:attr:`SkillWrite.error`), never an exception.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from filelock import FileLock, Timeout

from skills_lib import SEED_SKILLS_DIR

MAX_LISTED = 12
"""Block B shows at most this many modules, newest first."""
SKILL_NAME = re.compile(r"^[a-z][a-z0-9]*(?:_[a-z0-9]+)*$")
MAX_NAME_CHARS = 64
"""Longest skill name (a module file name must stay well inside the file system's limit)."""
MAX_ERROR_CHARS = 4096
LOCK_NAME = ".skills.lock"
STAGING_DIR = ".staging"
LOCK_TIMEOUT_S = 30.0
STALE_STAGING_S = 3600.0
log = logging.getLogger(__name__)


class SkillNameError(ValueError):
    """A skill name that is not a plain snake_case module name, or clashes with a seed skill."""


def seed_skill_names() -> frozenset[str]:
    """Module names of the seed skills (``motion``, ``gripper``, ...)."""
    return frozenset(p.stem for p in SEED_SKILLS_DIR.glob("*.py") if p.stem != "__init__")


def validate_skill_name(name: str) -> str:
    """``name`` if it can be a learned skill module, else :class:`SkillNameError`."""
    if not isinstance(name, str):
        raise SkillNameError(f"skill name {name!r} is not a string")
    if len(name) > MAX_NAME_CHARS:
        raise SkillNameError(f"skill name {name[:40]!r}... has {len(name)} characters; use at most {MAX_NAME_CHARS}")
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


ImportCheck = Callable[[str, Path], "str | None"]
"""``check(name, staging_dir)`` imports ``skills.<name>`` with ``staging_dir`` (inside the
library root) searched first, somewhere safe (the sandbox); returns an error text or None."""


class SkillLibrary:
    """Learned skill modules in one directory.

    Args:
        root: the library directory (created if missing).
        lock_timeout: seconds a write or reset waits for another process's lock.
    """

    def __init__(self, root: str | os.PathLike, lock_timeout: float = LOCK_TIMEOUT_S):
        self.root = Path(root).expanduser().resolve()
        self.root.mkdir(parents=True, exist_ok=True)
        self.lock_timeout = float(lock_timeout)
        self._lock = FileLock(str(self.root / LOCK_NAME), timeout=self.lock_timeout)

    def __repr__(self) -> str:
        return f"SkillLibrary({str(self.root)!r})"

    def __reduce__(self):  # pickle and deepcopy (a wrapper's recorded arguments) by root: the lock is per process
        return (SkillLibrary, (str(self.root), self.lock_timeout))

    def path_of(self, name: str) -> Path:
        return self.root / f"{validate_skill_name(name)}.py"

    def names(self) -> list[str]:
        """Every learned skill, newest first (by modification time, then name)."""
        files = [p for p in self.root.glob("*.py") if SKILL_NAME.match(p.stem) and len(p.stem) <= MAX_NAME_CHARS]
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
                out.append((name, self.path_of(name).read_text(errors="replace")))
            except (FileNotFoundError, SkillNameError):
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
        """Stage skill ``name``, import-check it there, and only then move it into the library.

        Never raises for a bad name, bad source, a failing or hanging check, or a busy lock:
        the returned :class:`SkillWrite` says what went wrong.
        """
        try:
            path = self.path_of(name)
        except SkillNameError as e:
            return SkillWrite(str(name)[:MAX_NAME_CHARS], self.root, str(e))
        try:
            staging = Path(tempfile.mkdtemp(prefix=f"{name}.", dir=self._staging_root()))
        except OSError as e:
            return SkillWrite(name, path, f"skills/{name}.py was not written: the library is not writable ({e})")
        try:
            staged = staging / path.name
            try:
                self._write_file(staged, source)
            except (OSError, UnicodeError, TypeError) as e:
                return SkillWrite(name, path, f"skills/{name}.py was rejected and reverted: it cannot be saved ({e})")
            if check is not None:
                try:
                    error = check(name, staging)
                except Exception as e:  # noqa: BLE001 - a failing check is the skill's error, not the caller's
                    error = f"the import check failed: {type(e).__name__}: {e}"
                if error is not None:
                    return SkillWrite(
                        name,
                        path,
                        _clip(f"skills/{name}.py was rejected and reverted (the library is unchanged): {error}"),
                    )
            try:
                with self._lock:
                    os.replace(staged, path)
            except Timeout:
                return SkillWrite(
                    name,
                    path,
                    f"skills/{name}.py was not written: the skill library was busy (another "
                    f"process held its lock for over {self.lock_timeout:g} s); send it again",
                )
            except OSError as e:
                return SkillWrite(name, path, f"skills/{name}.py was not written: {e}")
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        return SkillWrite(name, path)

    def reset(self) -> None:
        """Remove every learned skill (independent trials start from the seed skills only)."""
        try:
            with self._lock:
                self._remove_all()
        except Timeout:
            log.warning(
                "the skill library %s stayed locked for %g s; emptying it without the lock",
                self.root,
                self.lock_timeout,
            )
            self._remove_all()

    def _remove_all(self) -> None:
        for p in self.root.glob("*.py"):
            p.unlink(missing_ok=True)
        shutil.rmtree(self.root / "__pycache__", ignore_errors=True)
        staging = self.root / STAGING_DIR
        now = time.time()
        for d in staging.glob("*") if staging.is_dir() else ():
            try:
                if now - d.stat().st_mtime > STALE_STAGING_S:  # left behind by a killed process
                    shutil.rmtree(d, ignore_errors=True)
            except OSError:
                continue

    def _staging_root(self) -> Path:
        staging = self.root / STAGING_DIR
        staging.mkdir(exist_ok=True)
        return staging

    @staticmethod
    def _write_file(path: Path, text: str) -> None:
        data = text.encode("utf-8")
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def _clip(text: str, limit: int = MAX_ERROR_CHARS) -> str:
    if len(text) <= limit:
        return text
    return text[:200] + f" [... {len(text) - limit} characters cut ...] " + text[-(limit - 240) :]
