"""Write seed-skill phase machines back as source code for a generated control program.

:func:`constructor_source` turns an instance (``PickPlace(...)``, ``HandleMove(...)``)
into the constructor call that rebuilds it, checks that the call really does, and writes
the path planner of a handle move as a small function.
"""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np

from vlcp_gym.errors import VLCPError


class CodegenError(VLCPError, ValueError):
    """A machine that cannot be written as code (the message says which part)."""


def _literal(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return repr([round(float(v), 4) for v in value.ravel()])
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_literal(v) for v in value) + "]"
    if isinstance(value, (float, np.floating)):
        return repr(round(float(value), 4))
    if isinstance(value, np.integer):
        return repr(int(value))
    return repr(value)


PATH_MAKERS = {
    "drawer": "    return slide_path(handle_axis(o, {joint!r}), {goal!r} - float(o['fixtures'][{joint!r}][0]))",
    "door": ("    sites = o['fixture_sites']\n"
             "    return arc_path(sites[{handle!r}], sites[{hinge!r}],\n"
             "                    opening_sign(o, {joint!r}) * ({goal!r} - float(o['fixtures'][{joint!r}][0])))"),
    "knob": "    return turn_path({goal!r} - float(o['fixtures'][{joint!r}][0]))",
}
"""Source of a handle path planned when the handle is taken, by the kind of part."""


def path_maker_source(fn: Any, name: str) -> str:
    """``def <name>(o): ...`` for the expert's ``make_path`` closure over (joint, part, goal)."""
    cells = dict(zip(fn.__code__.co_freevars, (c.cell_contents for c in fn.__closure__ or ())))
    if not {"joint", "part", "goal"} <= set(cells) or cells["part"].kind not in PATH_MAKERS:
        raise CodegenError(f"cannot write the path planner {fn.__qualname__} (closure {sorted(cells)})")
    joint, goal = cells["joint"], round(float(cells["goal"]), 4)
    body = PATH_MAKERS[cells["part"].kind].format(joint=joint, goal=goal, handle=f"{joint}_handle",
                                                 hinge=f"{joint}_hinge")
    return f"def {name}(o):\n{body}"


def constructor_source(machine: Any, index: int = 0, **overrides: Any) -> tuple[list[str], str, list[str]]:
    """``(import lines, constructor expression, helper defs)`` that rebuild ``machine`` in code.

    ``overrides`` replace constructor arguments (``resume=True``: the machine picks up the move where
    the observation shows it).
    """
    cls = type(machine)
    if not cls.__module__.startswith("skills_lib.skills."):
        raise CodegenError(f"{cls.__name__} is not a seed skill (module {cls.__module__}); cannot write it")
    module = "skills." + cls.__module__.rsplit(".", 1)[-1]
    state = vars(machine)
    args, defs, names = [], [], {cls.__name__: cls}
    for name, param in inspect.signature(cls).parameters.items():
        if name in overrides:
            args.append(f"{name}={_literal(overrides[name])}")
            continue
        attr = next((a for a in (name, f"fixed_{name}", f"_{name}") if a in state), None)
        if attr is None:
            if param.default is inspect.Parameter.empty:
                raise CodegenError(f"{cls.__name__}({name}=...) is not stored on the instance; cannot write it")
            continue
        value = state[attr]
        if callable(value):
            helper = f"{name}_{index}"
            defs.append(path_maker_source(value, helper))
            names[helper] = value
            args.append(f"{name}={helper}")
        else:
            args.append(f"{name}={_literal(value)}")
    expr = f"{cls.__name__}({', '.join(args)})"
    rebuilt = vars(eval(expr, names))
    skip = {"phase", *overrides, *(f"_{k}" for k in overrides)}
    for key, value in state.items():
        if key not in skip and not callable(value) and not _same(value, rebuilt.get(key)):
            raise CodegenError(f"{expr} does not rebuild {cls.__name__}.{key}={value!r}; cannot write it")
    imports = [f"from {module} import {cls.__name__}"]
    if defs:
        imports.append("from skills.articulated import arc_path, handle_axis, opening_sign, slide_path, turn_path")
    return imports, expr, defs


def _same(a: Any, b: Any) -> bool:
    try:
        if isinstance(a, (np.ndarray, list, tuple)) or isinstance(b, (np.ndarray, list, tuple)):
            return np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), atol=1e-4, equal_nan=True)
        if isinstance(a, float) or isinstance(b, float):
            return float(a) == float(b) or abs(float(a) - float(b)) < 1e-4  # == for inf
    except (TypeError, ValueError):
        return False
    return a == b
