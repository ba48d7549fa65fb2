"""Per-step overhead of running control code in the sandbox worker instead of in process.

    python -m benchmarks.sandbox_overhead [--calls 5000]

The same program (Block A's ``approach_above`` example: one DLS step with orientation)
is called with the same observation of ``alphabet_soup`` in process and through
:class:`agents.sandbox.Sandbox`, interleaved in rounds; the overhead per step is the
median sandboxed call minus the median in-process call. Target: median <= 0.2 ms.
"""

from __future__ import annotations

import argparse
import sys
import time
import types

import gymnasium as gym
import numpy as np

import vlcp_gym  # noqa: F401  (first: it picks the headless GL backend)
from agents.protocols import get_protocol
from agents.sandbox import Sandbox
from benchmarks.report import machine, write_section
from skills_lib import SEED_SKILLS_DIR

TARGET_MS = 0.2


def in_process(source: str):
    sys.path.insert(0, str(SEED_SKILLS_DIR.parent))  # `skills` as generated code imports it
    module = types.ModuleType("control")
    exec(compile(source, "<control>", "exec"), module.__dict__)  # noqa: S102 - the same program, in process
    return module.control


def timed(fn, n: int) -> np.ndarray:
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        fn(i)
        out[i] = time.perf_counter() - t0
    return out * 1e3


def in_episode(env, call, steps: int) -> np.ndarray:
    """Time of each ``call(obs)`` with an ``env.step`` between calls (the worker idles as in use)."""
    obs, _ = env.reset(seed=0)
    out = np.empty(steps)
    for i in range(steps):
        t0 = time.perf_counter()
        action = call(obs, i)
        out[i] = time.perf_counter() - t0
        obs, *_ = env.step(np.clip(action, env.action_space.low, env.action_space.high))
    return out * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=5000)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--no-write", action="store_true")
    a = ap.parse_args()
    env = gym.make("VLCP/ObjectPicks-v0", task="alphabet_soup", disable_env_checker=True)
    obs, _ = env.reset(seed=0)
    source = (get_protocol("full").examples_dir / "approach_above.py").read_text()  # the full seed skills
    control = in_process(source)
    local, boxed = [], []
    with Sandbox() as sandbox:
        isolation = sandbox.isolation
        assert sandbox.load(source) is None
        for _ in range(a.rounds):
            local.append(timed(lambda i: control({**obs, "step": i, "block_step": i}, obs["ee_jacobian"]), a.calls))
            boxed.append(timed(lambda i: sandbox.call(obs, obs["ee_jacobian"], i, i), a.calls))
        step_local = in_episode(env, lambda o, i: control({**o, "step": i, "block_step": i}, o["ee_jacobian"]), 400)
        step_boxed = in_episode(env, lambda o, i: sandbox.call(o, o["ee_jacobian"], i, i), 400)
    local_ms, boxed_ms = np.concatenate(local), np.concatenate(boxed)
    loop_overhead = float(np.median(step_boxed) - np.median(step_local))
    overhead = float(np.median(boxed_ms) - np.median(local_ms))
    p90 = float(np.percentile(boxed_ms, 90) - np.percentile(local_ms, 90))
    verdict = "meets" if max(overhead, loop_overhead) <= TARGET_MS else "MISSES"
    body = "\n".join(
        [
            "## Sandbox overhead per control step (`benchmarks/sandbox_overhead.py`)",
            "",
            (
                f"Command: `python -m benchmarks.sandbox_overhead --calls {a.calls} --rounds {a.rounds}`; "
                f"{machine()}; program: Block A example `approach_above` (one 6-D DLS step); {a.rounds} interleaved "
                f"rounds of {a.calls} calls; worker: a fresh interpreter confined by `{isolation}` "
                "(`Sandbox.isolation`: bubblewrap namespaces, seccomp filter, rlimits), over a socket pair, the "
                "observation's arrays (each in its dtype) per step in a checked, sequence-numbered frame."
            ),
            "",
            "| measure | median | p90 |",
            "|---|---|---|",
            f"| `control(obs, J)` in process | {np.median(local_ms):.3f} ms | {np.percentile(local_ms, 90):.3f} ms |",
            f"| `control(obs, J)` in the sandbox | {np.median(boxed_ms):.3f} ms | "
            f"{np.percentile(boxed_ms, 90):.3f} ms |",
            f"| **overhead per step** | **{overhead:.3f} ms** | {p90:.3f} ms |",
            (
                f"| overhead per step inside an episode (an `env.step` between calls, 400 steps) | "
                f"{loop_overhead:.3f} ms | {np.percentile(step_boxed, 90) - np.percentile(step_local, 90):.3f} ms |"
            ),
            "",
            f"The overhead {verdict} the target of median <= {TARGET_MS} ms.",
        ]
    )
    print(body)
    if not a.no_write:
        write_section("sandbox_overhead", body)
    env.close()


if __name__ == "__main__":
    main()
