"""Run generated control code out of the simulator's process, with a time limit per call.

The worker is a fresh interpreter (``agents/sandbox_worker.py``, started by exec like
multiprocessing's ``spawn``: never a bare fork of a process that holds a GL context).
It gets copies of ``obs`` and ``J`` as one flat float64 buffer per step and sends back
8 numbers; it cannot reach the simulator. A call that exceeds its time limit kills the
worker and starts a new one (:class:`ControlTimeout`); a program that raises, or returns
something malformed, raises :class:`ControlError` with the worker's traceback.
"""

from __future__ import annotations

import os
import pickle
import select
import socket
import subprocess
import sys
import time
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from skills_lib import SEED_SKILLS_DIR

WORKER_SCRIPT = Path(__file__).with_name("sandbox_worker.py")
CALL_TIME_LIMIT_S = 0.25
LOAD_TIME_LIMIT_S = 10.0
START_TIME_LIMIT_S = 30.0
SPIN_S = 0.002
"""How long a request busy-waits for its reply before it sleeps in ``poll`` (s)."""
RANGE_TOLERANCE = 0.15
"""How far (rad, or gripper units) an action may leave the action space before it is an error:
more than one capped IK step (``dq_cap`` 0.1) past a joint limit; less is clipped."""


class SandboxError(RuntimeError):
    """The sandbox could not do what was asked (the message says why)."""


class ControlError(SandboxError):
    """The control program raised or returned something that is not an action."""


class ControlTimeout(ControlError):
    """A call ran past its time limit; the worker was restarted and the program is gone."""


def check_action(action: np.ndarray, low: np.ndarray, high: np.ndarray, tol: float = RANGE_TOLERANCE) -> str | None:
    """An error text when ``action`` has NaN/inf or leaves ``[low, high]`` by more than ``tol``."""
    if not np.isfinite(action).all():
        bad = [i for i in range(action.size) if not np.isfinite(action[i])]
        return f"control returned non-finite values at indices {bad}: {np.array2string(action, precision=3)}"
    outside = (action < low - tol) | (action > high + tol)
    if outside.any():
        i = int(np.flatnonzero(outside)[0])
        what = "gripper" if i == 7 else f"joint{i + 1}"
        return (
            f"control returned {what}={action[i]:.3f}, outside its range [{low[i]:.3f}, {high[i]:.3f}]; "
            "joint targets are absolute positions (rad), the gripper is 0 closed .. 1 open"
        )
    return None


def obs_layout(obs: dict[str, Any]) -> dict[str, list]:
    """``entries``: ``(key, sub key or None, shape)`` of every array in buffer order;
    ``dicts``: the keys whose values are dicts (kept even when empty)."""
    entries, dicts = [], []
    for key, value in obs.items():
        if isinstance(value, dict):
            dicts.append(key)
            entries.extend((key, sub, np.shape(v)) for sub, v in value.items())
        else:
            entries.append((key, None, np.shape(value)))
    return {"entries": entries, "dicts": dicts}


def _layout_key(obs: dict[str, Any]) -> tuple:
    return tuple((k, tuple(v) if isinstance(v, dict) else None) for k, v in obs.items())


class Sandbox:
    """One worker process that holds the active control program.

    Args:
        library_dir: learned-skill directory appended to ``skills.__path__`` in the worker.
        call_time_limit: seconds one ``control(obs, J)`` call may take.
        load_time_limit: seconds loading a program (or import-checking a skill) may take.
    """

    def __init__(self, library_dir: str | os.PathLike | None = None, call_time_limit: float = CALL_TIME_LIMIT_S,
                 load_time_limit: float = LOAD_TIME_LIMIT_S):
        if call_time_limit <= 0 or load_time_limit <= 0:
            raise ValueError(f"time limits must be > 0 s; got call {call_time_limit}, load {load_time_limit}")
        self.library_dir = None if library_dir is None else str(Path(library_dir).resolve())
        self.call_time_limit = float(call_time_limit)
        self.load_time_limit = float(load_time_limit)
        self.restarts = 0
        self._proc: subprocess.Popen | None = None
        self._conn: Connection | None = None
        self._layout_key: tuple | None = None
        self._keys: list[tuple[str, str | None]] = []
        self.has_control = False

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        if self._proc is not None:
            return
        parent, child = socket.socketpair()
        args = [sys.executable, "-I", "-B", str(WORKER_SCRIPT), str(child.fileno()), str(SEED_SKILLS_DIR.parent)]
        if self.library_dir:
            args.append(self.library_dir)
        self._proc = subprocess.Popen(args, pass_fds=(child.fileno(),), stdin=subprocess.DEVNULL, close_fds=True)
        child.close()
        self._conn = Connection(parent.detach())
        self._poller = select.poll()
        self._poller.register(self._conn.fileno(), select.POLLIN)
        self._layout_key = None
        self.has_control = False
        reply = self._request(b"", START_TIME_LIMIT_S, "starting the worker", send=False)
        if reply != b"O":
            raise SandboxError(f"the sandbox worker did not start: {reply!r}")

    def close(self) -> None:
        proc, conn = self._proc, self._conn
        self._proc = self._conn = None
        self.has_control = False
        if conn is not None:
            try:
                conn.send_bytes(b"Q")
            except OSError:
                pass
            conn.close()
        if proc is not None:
            try:
                proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    def restart(self) -> None:
        """Kill the worker (it may be stuck) and start a fresh one with no program."""
        if self._proc is not None:
            self._proc.kill()
            self._proc.wait()
        if self._conn is not None:
            self._conn.close()
        self._proc = self._conn = None
        self.restarts += 1
        self.start()

    def __enter__(self) -> Sandbox:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        if getattr(self, "_proc", None) is not None:
            self.close()

    # ------------------------------------------------------------------ requests
    def _request(self, msg: bytes, limit: float, what: str, send: bool = True) -> bytes:
        if self._conn is None:
            self.start()
        conn = self._conn
        try:
            if send:
                conn.send_bytes(msg)
            if self._wait(limit):
                return conn.recv_bytes()
        except (EOFError, OSError) as e:
            self.restart()
            raise ControlError(f"the sandbox worker died while {what} ({type(e).__name__}); it was restarted") from e
        self.restart()
        raise ControlTimeout(f"{what} took longer than {limit:g} s (an endless loop?); the worker was restarted")

    def _wait(self, limit: float) -> bool:
        """Whether a reply came within ``limit`` s. A short spin first: a control call answers
        in about 0.1 ms, and sleeping in ``poll`` would add the scheduler's wake-up latency."""
        poller = self._poller
        deadline = time.perf_counter() + min(SPIN_S, limit)
        while time.perf_counter() < deadline:
            if poller.poll(0):
                return True
        return bool(poller.poll(max(0.0, limit - SPIN_S) * 1e3))

    def load(self, source: str) -> str | None:
        """Load a control program; None on success, else the error (the previous program stays)."""
        try:
            reply = self._request(b"L" + source.encode(), self.load_time_limit, "loading the control program")
        except ControlError as e:
            return str(e)
        if reply == b"O":
            self.has_control = True
            return None
        return f"loading the control block failed:\n{reply[1:].decode(errors='replace')}"

    def check_import(self, name: str) -> str | None:
        """Import ``skills.<name>`` afresh in the worker; None on success, else the error."""
        try:
            reply = self._request(b"I" + name.encode(), self.load_time_limit, f"importing skills.{name}")
        except ControlError as e:
            return str(e)
        return None if reply == b"O" else reply[1:].decode(errors="replace")

    def _send_layout(self, obs: dict[str, Any]) -> None:
        layout = obs_layout(obs)
        reply = self._request(b"Y" + pickle.dumps(layout), self.load_time_limit, "sending the observation layout")
        if reply != b"O":
            raise SandboxError(f"the worker refused the observation layout: {reply!r}")
        self._keys = [(k, s) for k, s, _ in layout["entries"]]

    def call(self, obs: dict[str, Any], J: np.ndarray, step: int = 0, block_step: int = 0) -> np.ndarray:
        """``control(obs, J)`` in the worker: the (8,) action, or :class:`ControlError`."""
        if not self.has_control:
            raise ControlError("no control program is loaded")
        key = _layout_key(obs)
        if key != self._layout_key:
            self._send_layout(obs)
            self._layout_key = key
        parts = [obs[k] if s is None else obs[k][s] for k, s in self._keys]
        parts.append(J)
        flat = np.concatenate([np.ravel(p) for p in parts]).astype(np.float64, copy=False)
        header = np.array([step, block_step], dtype=np.int64).tobytes()
        try:
            reply = self._request(b"S" + header + flat.tobytes(), self.call_time_limit, "a control(obs, J) call")
        except ControlError:  # timed out or died: the restarted worker has no program
            self.has_control = False
            raise
        if reply[:1] == b"A":
            return np.frombuffer(reply, dtype=np.float64, offset=1).copy()
        raise ControlError(f"control(obs, J) raised:\n{reply[1:].decode(errors='replace')}")


def measure_overhead(sandbox: Sandbox, obs: dict[str, Any], calls: int = 2000) -> dict[str, float]:
    """Median and p90 of one sandboxed call minus the same call in process (ms)."""
    times = []
    for i in range(calls):
        t0 = time.perf_counter()
        sandbox.call(obs, obs["ee_jacobian"], i, i)
        times.append(time.perf_counter() - t0)
    arr = np.array(times[calls // 10 :]) * 1e3
    return {"median_ms": float(np.median(arr)), "p90_ms": float(np.percentile(arr, 90)), "calls": float(arr.size)}
