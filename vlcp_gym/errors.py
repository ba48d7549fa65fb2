"""The one base of this project's own exceptions.

Every specific error of ``vlcp_gym``, ``agents`` and ``vlcp_bench`` derives from
:class:`VLCPError` and keeps its standard base (``class UnknownTaskError(VLCPError, KeyError)``),
so ``except VLCPError`` catches what the project raises on purpose and ``except KeyError``
still works where it did. It lives here, in a module that imports nothing, because every
other package may import ``vlcp_gym`` but not the reverse. ``skills_lib`` may import neither
(it runs inside the sandbox), so :class:`skills_lib.library.SkillNameError` keeps only its
``ValueError`` base; ``agents.reply`` reports it to the model as ``BadSkillNameError``, a
``VLCPError``.

Two exceptions are not errors and stay outside on purpose: :class:`agents.llm.Cancelled` (and
its :class:`~agents.llm.BudgetExhausted`) is the sweep stopping an episode, not a failure:
an ``except VLCPError`` that reports failures must not catch it; ``agents.sandbox._Malformed``
never leaves the sandbox channel (it becomes a :class:`~agents.sandbox.SandboxError`).
"""

from __future__ import annotations

__all__ = ["UnknownPartError", "VLCPError"]


class VLCPError(Exception):
    """Base of every error that VLCP-Gym raises on purpose (with a message that names the bad value)."""


class UnknownPartError(VLCPError, ValueError):
    """A predicate names a fixture or region that has no moving part."""
