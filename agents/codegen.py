"""Write seed-skill phase machines back as source code for a generated control program.

A machine (``PickPlace``, ``HandleMove``) says what it was built with through its public
``spec()``: plain data (numbers, names, a handle path as ``(kind, goal)``), no callables.
:func:`constructor_source` writes that as the constructor call and checks that the call
rebuilds the same spec.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vlcp_gym.errors import VLCPError


class CodegenError(VLCPError, ValueError):
    """A machine that cannot be written as code (the message says which part)."""


def _literal(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return repr([round(float(v), 4) for v in value.ravel()])
    if isinstance(value, (list, tuple)):
        return (
            ("[" if isinstance(value, list) else "(")
            + ", ".join(_literal(v) for v in value)
            + ("]" if isinstance(value, list) else ("," if len(value) == 1 else "") + ")")
        )
    if isinstance(value, (float, np.floating)):
        return repr(round(float(value), 4))
    if isinstance(value, np.integer):
        return repr(int(value))
    if value is None or isinstance(value, (bool, int, str)):
        return repr(value)
    raise CodegenError(f"{value!r} is not data that a program can spell")


def constructor_source(machine: Any, **overrides: Any) -> tuple[list[str], str]:
    """``(import lines, constructor expression)`` that rebuild ``machine`` in code.

    ``overrides`` are added constructor arguments (``resume=True``: the machine picks up the
    move where the observation shows it).
    """
    cls = type(machine)
    if not cls.__module__.startswith("skills_lib.skills.") or not hasattr(machine, "spec"):
        raise CodegenError(f"{cls.__name__} is not a seed phase machine (module {cls.__module__}); cannot write it")
    try:
        spec = machine.spec()
    except ValueError as err:
        raise CodegenError(str(err)) from None
    args = {**spec, **overrides}
    expr = f"{cls.__name__}({', '.join(f'{k}={_literal(v)}' for k, v in args.items())})"
    rebuilt = eval(expr, {cls.__name__: cls}).spec()  # noqa: S307 - our own text, checked before it is used
    for key, value in spec.items():
        if not _same(value, rebuilt.get(key)):
            raise CodegenError(f"{expr} does not rebuild {cls.__name__} {key}={value!r}; cannot write it")
    return [f"from skills.{cls.__module__.rsplit('.', 1)[-1]} import {cls.__name__}"], expr


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (np.ndarray, list, tuple)) or isinstance(b, (np.ndarray, list, tuple)):
        try:
            return bool(np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), atol=1e-4, equal_nan=True))
        except (TypeError, ValueError):
            return list(a) == list(b)
    if isinstance(a, float) or isinstance(b, float):
        return a == b or abs(float(a) - float(b)) < 1e-4
    return a == b
