"""Fake model servers on 127.0.0.1 (OpenAI- and Anthropic-compatible) for end-to-end tests.

Each server answers from a script of :class:`Turn` items (one per request, the last one
repeats) and records every request body it received.
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

HOLD = "import numpy as np\n\ndef control(obs, J):\n    return np.append(obs['arm_ctrl'], 1.0)"
"""A control program that holds the arm still with the gripper open."""


@dataclass
class Turn:
    """One scripted answer: a reply text, or an HTTP error status, after ``delay`` seconds."""

    text: str = ""
    status: int = 200
    delay: float = 0.0
    prompt_tokens: int = 3000
    cached_tokens: int = 2000
    output_tokens: int = 120


class FakeModelServer:
    """An HTTP server in a thread; ``flavour`` is ``"openai"`` or ``"anthropic"``."""

    def __init__(self, flavour: str, script: list[Turn], api_key: str | None = None, die_after: int | None = None):
        if flavour not in ("openai", "anthropic"):
            raise ValueError(f"flavour {flavour!r}; expected 'openai' or 'anthropic'")
        self.flavour = flavour
        self.api_key = api_key  # when set, a request with another key gets 401
        self.die_after = die_after  # when set, the server stops listening after that many requests
        self.script = list(script)
        self.requests: list[dict] = []
        self.paths: list[str] = []
        self.headers: list[dict] = []
        self._lock = threading.Lock()
        self._stopped = False
        self._server = ThreadingHTTPServer(("127.0.0.1", 0), self._handler())
        self._server.daemon_threads = True
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)

    @property
    def api_base(self) -> str:
        return f"http://127.0.0.1:{self._server.server_port}" + ("/v1" if self.flavour == "openai" else "")

    def __enter__(self) -> FakeModelServer:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def stop(self) -> None:
        """Stop listening (idempotent): later requests are refused."""
        with self._lock:
            if self._stopped:
                return
            self._stopped = True
        self._server.shutdown()
        self._server.server_close()

    def _next(self, body: dict, path: str, headers: dict) -> Turn:
        with self._lock:
            self.requests.append(body)
            self.paths.append(path)
            self.headers.append(headers)
            return self.script.pop(0) if len(self.script) > 1 else self.script[0]

    def _payload(self, turn: Turn, model: str) -> dict:
        if self.flavour == "openai":
            return {
                "id": "chatcmpl-fake",
                "object": "chat.completion",
                "created": 0,
                "model": model,
                "choices": [
                    {"index": 0, "message": {"role": "assistant", "content": turn.text}, "finish_reason": "stop"}
                ],
                "usage": {
                    "prompt_tokens": turn.prompt_tokens,
                    "completion_tokens": turn.output_tokens,
                    "total_tokens": turn.prompt_tokens + turn.output_tokens,
                    "prompt_tokens_details": {"cached_tokens": turn.cached_tokens},
                },
            }
        return {
            "id": "msg_fake",
            "type": "message",
            "role": "assistant",
            "model": model,
            "content": [{"type": "text", "text": turn.text}],
            "stop_reason": "end_turn",
            "stop_sequence": None,
            "usage": {
                "input_tokens": turn.prompt_tokens - turn.cached_tokens,
                "output_tokens": turn.output_tokens,
                "cache_read_input_tokens": turn.cached_tokens,
                "cache_creation_input_tokens": 0,
            },
        }

    def _handler(self):
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):  # keep test output quiet
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers.get("Content-Length", 0))) or b"{}")
                turn = server._next(body, self.path, dict(self.headers))
                if server.die_after is not None and len(server.requests) >= server.die_after:
                    threading.Thread(target=server.stop, daemon=True).start()
                if server.api_key is not None:
                    given = self.headers.get("x-api-key") or self.headers.get("Authorization", "").removeprefix(
                        "Bearer "
                    )
                    if given != server.api_key:
                        turn = Turn(status=401)
                if turn.delay:
                    time.sleep(turn.delay)
                if turn.status != 200:
                    data = json.dumps({"error": {"message": f"fake error {turn.status}", "type": "fake"}}).encode()
                else:
                    data = json.dumps(server._payload(turn, body.get("model", "fake"))).encode()
                try:
                    self.send_response(turn.status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):  # the client timed out and left
                    pass

        return Handler


def control_reply(body: str, skills: dict[str, str] | None = None, prose: str = "Plan: next block.") -> str:
    """A reply text under the output contract."""
    parts = [prose]
    for name, src in (skills or {}).items():
        parts.append(f"# skills/{name}.py\n```python\n{src}\n```")
    parts.append(f"# control\n```python\n{body}\n```")
    return "\n\n".join(parts)
