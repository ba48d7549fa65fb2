"""Run generated control code out of the simulator's process: confined, with a time limit per call.

The worker is a fresh interpreter (``agents/sandbox_worker.py``, started by exec like
multiprocessing's ``spawn``: never a bare fork of a process that holds a GL context).
It gets copies of ``obs`` and ``J`` each step, every array in its own dtype in one frame
(:func:`obs_layout`), and sends back 8 numbers; it cannot reach the simulator.

**Isolation** (:attr:`Sandbox.isolation`). Where the kernel allows it the worker runs
under bubblewrap (``bwrap``): its own user, PID, network, IPC, UTS and cgroup
namespaces (no network at all, nothing it starts outlives it), no capabilities, a
scrubbed environment, a read-only view of only the Python installation, the seed skills,
the skill library and the worker script, a private size-limited ``/tmp``, and it dies
with its parent. In every mode the worker then applies resource limits (address space
:data:`MEMORY_LIMIT_BYTES`, file size, open files, no core dumps) and a seccomp filter
(no ``fork``/``exec``, no signals to other processes, no ``ptrace``) before it reads any
untrusted input. Where bubblewrap is missing or the kernel refuses its namespaces, the
worker runs with the limits, the filter and a scrubbed environment only (``"rlimits"``),
and a warning says so once per process. ``VLCP_SANDBOX=bwrap`` makes bubblewrap
mandatory (an error instead of the fallback); ``VLCP_SANDBOX=rlimits`` forces the fallback.

**The channel.** Every frame the worker sends is checked (magic, command, length, the
sequence number of the request it answers) and every receive has a deadline. A call
that runs past its limit is :class:`ControlTimeout`; anything malformed, a dead worker,
or a program that raises is :class:`ControlError`. After a timeout or a malformed frame
the worker is killed and restarted (the program is gone). Error texts are cut to
:data:`MAX_ERROR_CHARS` (the tail is kept) before anyone sees them.
"""

from __future__ import annotations

import json
import os
import pickle
import re
import select
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import IO, Any

import numpy as np

from agents.sandbox_confine import (  # noqa: F401  (re-exported: the sandbox's public names)
    _ISOLATION,
    BOX_LIBRARY,
    BOX_SEED,
    BOX_WORKER,
    BWRAP_ENV,
    ISOLATION_ENV,
    START_TIME_LIMIT_S,
    TMP_SIZE_BYTES,
    WORKER_SCRIPT,
    SandboxError,
    bwrap_args,
    bwrap_path,
    isolation_mode,
    log,
    seccomp_filter,
    worker_env,
)
from skills_lib import SEED_SKILLS_DIR

CALL_TIME_LIMIT_S = 0.25
LOAD_TIME_LIMIT_S = 10.0
SPIN_S = 0.002
"""How long a request busy-waits for its reply before it sleeps in ``poll`` (s), by default only while
this is the one running sandbox of its process (:class:`Sandbox`'s ``spin_s``)."""
RANGE_TOLERANCE = 0.15
"""How far (rad, or gripper units) an action may leave the action space before it is an error:
more than one capped IK step (``dq_cap`` 0.1) past a joint limit; less is clipped."""
MEMORY_LIMIT_BYTES = 1 << 30
"""The worker's address space (``RLIMIT_AS``): a 4 GB allocation is a ``MemoryError``."""
FILE_SIZE_LIMIT_BYTES = 16 << 20
"""Largest file the worker may write (``RLIMIT_FSIZE``), its stderr included."""
OPEN_FILES_LIMIT = 64
PROCESS_LIMIT = 64
"""``RLIMIT_NPROC`` under bubblewrap (threads count; new processes are refused by the seccomp filter)."""
MAX_ERROR_CHARS = 4096
"""Error text passed on (to the model, the logs) is cut to this many characters, keeping the tail."""
MAX_REPLY_BYTES = 64 * 1024
"""Largest frame body the worker may send (an error text; an action is 64 bytes)."""

MAGIC = b"VS"
HEADER = struct.Struct("<2scIQ")  # magic, command, body length, sequence number
PRINT_LINES = 20
PRINT_BYTES = 2048
"""What a program prints is kept in the worker: its last ``PRINT_LINES`` lines, at most ``PRINT_BYTES``."""
J_KEY = "\0J"
"""The layout's name for ``J`` (after the observation's arrays)."""
_REPLY_LIMITS = {b"O": 0, b"A": 64, b"E": MAX_REPLY_BYTES, b"T": PRINT_BYTES}
_SECRET_ENV = re.compile(r"(KEY|TOKEN|SECRET|PASSWORD|CREDENTIAL)", re.IGNORECASE)


class ControlError(SandboxError):
    """The control program raised or returned something that is not an action, or the worker misbehaved."""


class ControlTimeout(ControlError):
    """A call ran past its time limit; the worker was restarted and the program is gone."""


class _Malformed(Exception):
    """A frame from the worker that breaks the protocol."""


def clip_error(text: str, limit: int = MAX_ERROR_CHARS) -> str:
    """``text`` cut to at most ``limit`` characters, keeping its tail (where a traceback says what failed)."""
    text = str(text)
    if len(text) <= limit:
        return text
    note = f"[... {len(text) - limit} characters cut ...]\n"
    return note + text[len(text) - limit + len(note) :]


def _scrub_secrets(text: str) -> str:
    """``text`` without the value of any secret-looking variable of this process's environment."""
    for name, value in os.environ.items():
        if len(value) >= 8 and _SECRET_ENV.search(name) and value in text:
            text = text.replace(value, "***redacted***")
    return text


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


def _leaves(obs: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], Any]]:
    """``(path, value)`` of every array in ``obs``, depth first (dicts nest, e.g. masks by camera and name)."""
    out = []
    for key, value in obs.items():
        if isinstance(value, dict):
            out.extend(_leaves(value, (*prefix, key)))
        else:
            out.append(((*prefix, key), value))
    return out


def _dict_paths(obs: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    for key, value in obs.items():
        if isinstance(value, dict):
            out.append((*prefix, key))
            out.extend(_dict_paths(value, (*prefix, key)))
    return out


def obs_layout(obs: dict[str, Any]) -> dict[str, list]:
    """``entries``: ``(path, shape, dtype)`` of every array in buffer order (each padded to 8 bytes);
    ``dicts``: the paths of the dicts (kept even when empty). Arrays keep their dtype: uint8 images
    and masks travel as bytes."""
    entries = [(path, tuple(np.shape(v)), np.asarray(v).dtype.str) for path, v in _leaves(obs)]
    return {"entries": entries, "dicts": _dict_paths(obs)}


def _layout_key(obs: dict[str, Any]) -> tuple:
    return tuple((k, _layout_key(v) if isinstance(v, dict) else None) for k, v in obs.items())


def _packed(value: Any, dtype: str, size: int) -> bytes | None:
    """The bytes of one array in its layout's dtype (padded to 8 bytes); None if it no longer fits."""
    arr = np.asarray(value)
    if arr.size != size or arr.dtype.str != dtype:
        return None
    data = np.ascontiguousarray(arr).tobytes()
    return data + b"\0" * (-len(data) % 8)


# ---------------------------------------------------------------------- the sandbox
class Sandbox:
    """One confined worker process that holds the active control program.

    Args:
        library_dir: learned-skill directory appended to ``skills.__path__`` in the worker
            (read-only there).
        call_time_limit: seconds one ``control(obs, J)`` call may take.
        load_time_limit: seconds loading a program (or import-checking a skill) may take.
        seed_root: the folder that holds the ``skills`` package (default: ``skills_lib``).
        spin_s: how long a request busy-waits for its reply before it sleeps in ``poll`` (s).
            The spin saves a wake-up (a call answers in about 0.1 ms) when one episode has
            a core to itself; many episodes on few cores spend the CPU their workers need.
            Default (None): :data:`SPIN_S` while this is the only running sandbox of its
            process, else no spin.
    """

    _running = 0
    """Sandboxes of this process with a live worker."""
    _running_lock = threading.Lock()

    def __init__(
        self,
        library_dir: str | os.PathLike | None = None,
        call_time_limit: float = CALL_TIME_LIMIT_S,
        load_time_limit: float = LOAD_TIME_LIMIT_S,
        seed_root: str | os.PathLike | None = None,
        spin_s: float | None = None,
    ):
        if call_time_limit <= 0 or load_time_limit <= 0:
            raise ValueError(f"time limits must be > 0 s; got call {call_time_limit}, load {load_time_limit}")
        if spin_s is not None and not 0 <= spin_s < call_time_limit:
            raise ValueError(f"spin_s must be >= 0 s and below the call time limit {call_time_limit:g} s; got {spin_s}")
        self.spin_s = spin_s
        self._counted = False
        self.library_dir = None if library_dir is None else str(Path(library_dir).resolve())
        self.seed_root = str(Path(seed_root or SEED_SKILLS_DIR.parent).resolve())  # holds the `skills` package
        self.call_time_limit = float(call_time_limit)
        self.load_time_limit = float(load_time_limit)
        self.restarts = 0
        self._proc: subprocess.Popen | None = None
        self._sock: socket.socket | None = None
        self._stderr: IO[bytes] | None = None
        self._tmp: str | None = None
        self._seq = 0
        self._layout_key: tuple | None = None
        self._keys: list[tuple[tuple[str, ...], str, int]] = []  # (path, dtype, size) in buffer order
        self.has_control = False

    @property
    def isolation(self) -> str:
        """``"bwrap"`` (namespaces, read-only view, no network) or ``"rlimits"`` (the fallback)."""
        return isolation_mode()

    @property
    def effective_spin_s(self) -> float:
        """The spin of the next request: ``spin_s``, or by default :data:`SPIN_S` for a lone sandbox, else 0."""
        if self.spin_s is not None:
            return self.spin_s
        return SPIN_S if Sandbox._running <= 1 else 0.0

    # ------------------------------------------------------------------ lifecycle
    def _command(self, fd: int) -> list[str]:
        mode = isolation_mode()
        limits: dict[str, Any] = {
            "rlimits": {
                "RLIMIT_AS": MEMORY_LIMIT_BYTES,
                "RLIMIT_FSIZE": FILE_SIZE_LIMIT_BYTES,
                "RLIMIT_NOFILE": OPEN_FILES_LIMIT,
                "RLIMIT_CORE": 0,
            },
            "seccomp": seccomp_filter(),
        }
        if mode == "bwrap":  # the user namespace counts only the sandbox's own processes
            limits["rlimits"]["RLIMIT_NPROC"] = PROCESS_LIMIT
            head = [
                *bwrap_args(
                    bwrap_path() or "bwrap", self.seed_root, self.library_dir, bool(_ISOLATION.get("userns", "yes"))
                ),
                sys.executable,
            ]
            seed, library, script = BOX_SEED, BOX_LIBRARY if self.library_dir else "", BOX_WORKER
        else:
            limits.update(pdeathsig=True, parent_pid=os.getpid())
            head = [sys.executable]
            seed, library, script = self.seed_root, self.library_dir or "", str(WORKER_SCRIPT)
        return [*head, "-I", "-B", script, str(fd), seed, library, json.dumps(limits)]

    def start(self) -> None:
        """Start the worker (no-op when it runs); :class:`SandboxError` when it cannot start."""
        if self._proc is not None:
            return
        parent, child = socket.socketpair()
        try:
            self._stderr = tempfile.TemporaryFile()
            mode = isolation_mode()
            tmp = None if mode == "bwrap" else tempfile.mkdtemp(prefix="vlcp_sandbox_")
            env = worker_env() if tmp is None else {**worker_env(), "HOME": tmp, "TMPDIR": tmp}
            self._proc = subprocess.Popen(
                self._command(child.fileno()),
                pass_fds=(child.fileno(),),
                env=env,
                cwd=tmp or "/",
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=self._stderr,
                close_fds=True,
                start_new_session=True,
            )
            self._tmp = tmp
        except OSError as e:
            parent.close()
            raise SandboxError(f"the sandbox worker could not be started: {e}") from e
        finally:
            child.close()
        parent.setblocking(False)
        self._sock = parent
        self._poller = select.poll()
        self._poller.register(parent.fileno(), select.POLLIN)
        self._layout_key = None
        self.has_control = False
        self._seq = 0
        self._count(True)
        try:
            self._receive(0, START_TIME_LIMIT_S, b"O")
        except (_Malformed, EOFError, OSError, TimeoutError) as e:
            why = self._stderr_tail() or type(e).__name__
            self._kill()
            raise SandboxError(f"the sandbox worker did not start: {why}") from None

    def _count(self, running: bool) -> None:
        if running != self._counted:
            with Sandbox._running_lock:
                Sandbox._running += 1 if running else -1
            self._counted = running

    def _kill(self) -> None:
        proc, sock = self._proc, self._sock
        self._proc = self._sock = None
        self.has_control = False
        self._count(False)
        if proc is not None and proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGKILL)  # the worker (or bwrap) leads its own session
            except OSError:
                proc.kill()
            proc.wait()
        if sock is not None:
            sock.close()
        if self._stderr is not None:
            self._stderr.close()
            self._stderr = None
        tmp = getattr(self, "_tmp", None)
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)
            self._tmp = None

    def close(self) -> None:
        if self._sock is not None and self._proc is not None:
            try:
                self._sock.send(HEADER.pack(MAGIC, b"Q", 0, self._seq + 1))
                self._proc.wait(timeout=1.0)
            except (OSError, subprocess.TimeoutExpired):
                pass
        self._kill()

    def restart(self) -> None:
        """Kill the worker (it may be stuck) and start a fresh one with no program."""
        self._kill()
        self.restarts += 1
        self.start()

    def __enter__(self) -> Sandbox:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        if getattr(self, "_proc", None) is not None:
            self._kill()

    # ------------------------------------------------------------------ the channel
    def _stderr_tail(self, limit: int = 1500) -> str:
        f = self._stderr
        if f is None:
            return ""
        try:
            size = f.seek(0, os.SEEK_END)
            f.seek(max(0, size - limit))
            return f.read().decode(errors="replace").strip()
        except OSError:
            return ""

    def _wait(self, deadline: float) -> bool:
        """Whether the socket is readable before ``deadline``. A short spin first (``spin_s``): a control
        call answers in about 0.1 ms, and sleeping in ``poll`` would add the scheduler's wake-up latency."""
        poller = self._poller
        spin_s = self.effective_spin_s
        if spin_s > 0:
            spin = min(time.perf_counter() + spin_s, deadline)
            while time.perf_counter() < spin:
                if poller.poll(0):
                    return True
        left = deadline - time.perf_counter()
        return left > 0 and bool(poller.poll(left * 1e3))

    def _read(self, n: int, deadline: float) -> bytes:
        sock, chunks = self._sock, []
        assert sock is not None, "the worker is not running"
        while n:
            try:
                chunk = sock.recv(n)
            except BlockingIOError:
                if not self._wait(deadline):
                    raise TimeoutError from None
                continue
            if not chunk:
                raise EOFError
            chunks.append(chunk)
            n -= len(chunk)
        return chunks[0] if len(chunks) == 1 else b"".join(chunks)

    def _send(self, cmd: bytes, body: bytes, deadline: float) -> None:
        self._seq += 1
        data = memoryview(HEADER.pack(MAGIC, cmd, len(body), self._seq) + body)
        sock = self._sock
        assert sock is not None, "the worker is not running"
        while data:
            try:
                sent = sock.send(data)
            except BlockingIOError:
                left = deadline - time.perf_counter()
                if left <= 0 or not select.select([], [sock], [], left)[1]:
                    raise TimeoutError from None
                continue
            data = data[sent:]

    def _receive(self, seq: int, limit: float, *allowed: bytes) -> tuple[bytes, bytes]:
        deadline = time.perf_counter() + limit
        if not self._wait(deadline):
            raise TimeoutError
        magic, cmd, n, got = HEADER.unpack(self._read(HEADER.size, deadline))
        if magic != MAGIC or cmd not in allowed or n > _REPLY_LIMITS[cmd] or (cmd == b"A" and n != 64):
            raise _Malformed(f"a frame {magic + cmd!r} of {n} bytes")
        body = self._read(n, deadline) if n else b""
        if got != seq:
            raise _Malformed(f"the answer to request {got} came for request {seq}")
        if self._poller.poll(0):  # the worker answers each request with one frame: more is forged
            raise _Malformed("more than one frame for one request")
        return cmd, body

    def _request(self, cmd: bytes, body: bytes, limit: float, what: str, *allowed: bytes) -> tuple[bytes, bytes]:
        """Send one request and receive its answer; any failure kills the worker and is a :class:`ControlError`."""
        if self._proc is None:
            try:
                self.start()
            except SandboxError as e:
                raise ControlError(str(e)) from None
        try:
            self._send(cmd, body, time.perf_counter() + limit)
            return self._receive(self._seq, limit, *allowed)
        except TimeoutError:
            self._kill()
            self.restarts += 1
            raise ControlTimeout(
                f"{what} took longer than {limit:g} s (an endless loop?); the worker was restarted"
            ) from None
        except _Malformed as e:
            self._kill()
            self.restarts += 1
            raise ControlError(
                f"the sandbox worker sent a malformed reply while {what} ({e}); it was killed and "
                "restarted, and its program is gone"
            ) from None
        except (EOFError, OSError) as e:
            tail = self._stderr_tail(400)
            self._kill()
            self.restarts += 1
            raise ControlError(
                f"the sandbox worker died while {what} ({type(e).__name__}); it was restarted"
                + (f"; its last output:\n{tail}" if tail else "")
            ) from None

    def _error_text(self, body: bytes) -> str:
        return clip_error(_scrub_secrets(body.decode("utf-8", "replace")))

    def _sync(self, what: str) -> None:
        """A round trip: a frame left over from the last answer (a forged one) shows up here."""
        self._request(b"P", b"", self.load_time_limit, what, b"O")

    # ------------------------------------------------------------------ requests
    def load(self, source: str) -> str | None:
        """Load a control program; None on success, else the error (the previous program stays)."""
        try:
            data = source.encode("utf-8")
        except UnicodeEncodeError as e:
            return f"loading the control block failed: it is not valid UTF-8 text ({e.reason} at {e.start})"
        try:
            cmd, body = self._request(b"L", data, self.load_time_limit, "loading the control program", b"O", b"E")
            if cmd == b"O":
                self._sync("loading the control program")
        except ControlError as e:
            return clip_error(str(e))
        if cmd == b"O":
            self.has_control = True
            return None
        return clip_error(f"loading the control block failed:\n{self._error_text(body)}")

    def check_import(self, name: str, staging: str | os.PathLike | None = None) -> str | None:
        """Import ``skills.<name>`` afresh in the worker; None on success, else the error.

        ``staging``: a directory inside the library searched first (where
        :meth:`SkillLibrary.write <skills_lib.library.SkillLibrary.write>` puts a skill
        before it is checked).
        """
        rel = ""
        if staging is not None:
            if not self.library_dir:
                return "this sandbox has no skill library to stage skills in"
            rel = os.path.relpath(os.path.realpath(staging), self.library_dir)
            if rel.startswith(".."):
                return f"the staging directory {staging} is not inside the library {self.library_dir}"
        if not name.isidentifier() or len(name) > 200:
            return f"{name[:80]!r} is not a module name"
        what = f"importing skills.{name}"
        try:
            cmd, body = self._request(b"I", f"{name}\0{rel}".encode(), self.load_time_limit, what, b"O", b"E")
            if cmd == b"O":
                self._sync(what)
        except ControlError as e:
            return clip_error(str(e))
        return None if cmd == b"O" else self._error_text(body)

    def _send_layout(self, obs: dict[str, Any], J: np.ndarray) -> None:
        layout = obs_layout({**obs, J_KEY: np.asarray(J, dtype=np.float64)})
        self._request(b"Y", pickle.dumps(layout), self.load_time_limit, "sending the observation layout", b"O")
        self._keys = [(path, dtype, int(np.prod(shape))) for path, shape, dtype in layout["entries"]]

    def _payload(self, obs: dict[str, Any], J: np.ndarray) -> bytes | None:
        parts = []
        for path, dtype, size in self._keys:
            value: Any = obs
            for key in path:
                value = J if key == J_KEY else value[key]
            data = _packed(value, dtype, size)
            if data is None:
                return None
            parts.append(data)
        return b"".join(parts)

    def call(self, obs: dict[str, Any], J: np.ndarray, step: int = 0, block_step: int = 0) -> np.ndarray:
        """``control(obs, J)`` in the worker: the (8,) action, or :class:`ControlError`."""
        if not self.has_control:
            raise ControlError("no control program is loaded")
        try:
            key = _layout_key(obs)
            payload = self._payload(obs, J) if key == self._layout_key else None
            if payload is None:  # new keys, shapes or dtypes: tell the worker first
                self._send_layout(obs, J)
                self._layout_key = key
                payload = self._payload(obs, J)
                assert payload is not None, "the observation does not fit the layout just built from it"
            header = np.array([step, block_step], dtype=np.int64).tobytes()
            cmd, body = self._request(
                b"S", header + payload, self.call_time_limit, "a control(obs, J) call", b"A", b"E"
            )
        except ControlError:  # timed out, died or misbehaved: the restarted worker has no program
            self.has_control = False
            raise
        if cmd == b"A":
            return np.frombuffer(body, dtype=np.float64).copy()
        raise ControlError(f"control(obs, J) raised:\n{self._error_text(body)}")

    def printed(self) -> list[str]:
        """The last lines the program printed since the last call of this (at most ``PRINT_LINES``), and clear them.

        Raises :class:`ControlError` when the channel is broken (the worker is then restarted)."""
        if self._proc is None:
            return []
        try:
            cmd, body = self._request(b"T", b"", self.load_time_limit, "reading what the program printed", b"T")
        except ControlError:  # a malformed channel (a forged frame left over): the caller reports it
            self.has_control = False
            raise
        text = _scrub_secrets(body.decode("utf-8", "replace"))
        return [line for line in text.split("\n") if line][-PRINT_LINES:]
