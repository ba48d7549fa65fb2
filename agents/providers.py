"""Offline model providers for litellm: ``vlcp/scripted`` and ``file/<dir>``.

Both are ``litellm.CustomLLM`` handlers, so requests and replies travel through litellm
exactly like a hosted model's. Imported only by :func:`agents.llm.import_litellm`.

* ``vlcp/scripted``: the embedded scripted coder (:mod:`agents.scripted_coder`). Extra
  keyword arguments: ``error_rate`` (0), ``error_kinds`` (all), ``seed`` (0),
  ``recover`` (True). Usage holds real token counts of the request and the reply
  (litellm's tokenizer) and the cached-prefix tokens that the request's
  ``cache_control`` breakpoints would hit, priced at Claude Sonnet 4.5 list prices.
* ``file/<dir>``: every request becomes ``<dir>/request_<n>/`` with ``prompt.md`` (all
  text blocks in order, images linked), the images as PNG and ``request.json``; the
  reply is read from ``response.md`` in that folder once it appears and stops changing
  (``response_timeout`` seconds, default 3600). A person or a program plays the model.
"""

from __future__ import annotations

import base64
import hashlib
import json
import time
from pathlib import Path
from typing import Any

import litellm
from litellm import CustomLLM, ModelResponse

from agents.scripted_coder import ScriptedCoder, scripted_options

TOKENIZER_MODEL = "claude-sonnet-4-5"
"""Whose tokenizer and prices the offline usage numbers use."""
CACHE_TTL_S = 300.0
FILE_POLL_S = 0.1


def _tokens(messages: list[dict]) -> int:
    return int(litellm.token_counter(model=TOKENIZER_MODEL, messages=messages)) if messages else 0


class PrefixCache:
    """What a provider-side prompt cache would hold: request prefixes written at each
    ``cache_control`` mark, read back at the longest block boundary that matches one."""

    def __init__(self, ttl_s: float = CACHE_TTL_S):
        self.ttl_s = ttl_s
        self._expiry: dict[str, float] = {}

    @staticmethod
    def boundaries(messages: list[dict]) -> list[tuple[str, bool, list[dict]]]:
        """``(digest, marked, prefix messages)`` after every content block, in order."""
        out, h = [], hashlib.sha256()
        for i, msg in enumerate(messages):
            content = msg.get("content")
            blocks = content if isinstance(content, list) else [{"type": "text", "text": content}]
            for j, block in enumerate(blocks):
                plain = {k: v for k, v in block.items() if k != "cache_control"}
                h.update(json.dumps([msg["role"], plain], sort_keys=True).encode())
                prefix = [*messages[:i], {**msg, "content": blocks[: j + 1]}]
                out.append((h.copy().hexdigest(), "cache_control" in block, prefix))
        return out

    def account(self, messages: list[dict], now: float | None = None) -> tuple[int, int]:
        """``(cached tokens, cache-write tokens)`` of this request; remembers its marked prefixes."""
        now = time.monotonic() if now is None else now
        points = self.boundaries(messages)
        hits = [i for i, (digest, _, _) in enumerate(points) if self._expiry.get(digest, 0.0) > now]
        marks = [i for i, (_, marked, _) in enumerate(points) if marked]
        cached = _tokens(points[hits[-1]][2]) if hits else 0
        last = marks[-1] if marks else -1
        written = _tokens(points[last][2]) - cached if last >= 0 and (not hits or hits[-1] < last) else 0
        for i in marks:
            self._expiry[points[i][0]] = now + self.ttl_s
        return cached, max(0, written)


def _fill(model_response: ModelResponse, model: str, text: str, prompt: int, cached: int, written: int):
    model_response.choices[0].message.content = text
    model_response.model = model
    model_response.usage = litellm.Usage(
        prompt_tokens=prompt, completion_tokens=int(litellm.token_counter(model=TOKENIZER_MODEL, text=text)),
        total_tokens=0, prompt_tokens_details={"cached_tokens": cached}, cache_creation_input_tokens=written,
        cache_read_input_tokens=cached,
    )
    model_response.usage.total_tokens = model_response.usage.prompt_tokens + model_response.usage.completion_tokens
    return model_response


class ScriptedProvider(CustomLLM):
    """``vlcp/scripted``: the embedded scripted coder as a litellm provider."""

    def __init__(self):
        super().__init__()
        self.cache = PrefixCache()

    def completion(self, model: str, messages: list, *args, model_response: ModelResponse, optional_params: dict,
                   **kwargs) -> ModelResponse:
        try:
            errors, recover = scripted_options(optional_params or {})
        except ValueError as e:
            raise litellm.BadRequestError(message=f"vlcp/scripted: bad option: {e}", model=f"vlcp/{model}",
                                          llm_provider="vlcp") from e
        try:
            text = ScriptedCoder(errors, recover=recover).reply(messages)
        except Exception as e:
            raise litellm.BadRequestError(message=f"the scripted coder cannot answer: {type(e).__name__}: {e}",
                                          model=f"vlcp/{model}", llm_provider="vlcp") from e
        cached, written = self.cache.account(messages)
        return _fill(model_response, f"vlcp/{model}", text, _tokens(messages), cached, written)


def _prompt_markdown(messages: list[dict], folder: Path) -> tuple[str, list[dict]]:
    """``prompt.md`` text and the messages with images written out as PNG files."""
    lines, logged, k = [], [], 0
    for msg in messages:
        lines.append(f"# {msg['role']}\n")
        content = msg["content"] if isinstance(msg["content"], list) else [{"type": "text", "text": msg["content"]}]
        blocks = []
        for block in content:
            if block.get("type") == "image_url":
                k += 1
                name = f"image_{k:02d}.png"
                data = block["image_url"]["url"].split(",", 1)[-1]
                (folder / name).write_bytes(base64.b64decode(data))
                lines.append(f"![{name}]({name})\n")
                blocks.append({"type": "image_url", "image_url": {"url": name}})
            else:
                lines.append(block.get("text", "") + "\n")
                blocks.append(block)
        logged.append({**msg, "content": blocks})
    return "\n".join(lines), logged


class FileProvider(CustomLLM):
    """``file/<dir>``: requests as folders, replies from ``response.md``."""

    def completion(self, model: str, messages: list, *args, model_response: ModelResponse, optional_params: dict,
                   **kwargs) -> ModelResponse:
        root = Path(model).expanduser()
        root.mkdir(parents=True, exist_ok=True)
        n = 1 + max((int(p.name.split("_")[1]) for p in root.glob("request_*") if p.name.split("_")[1].isdigit()),
                    default=0)
        folder = root / f"request_{n:04d}"
        folder.mkdir()
        prompt, logged = _prompt_markdown(messages, folder)
        (folder / "prompt.md").write_text(prompt)
        (folder / "request.json").write_text(json.dumps({"messages": logged}, indent=1))
        timeout = float((optional_params or {}).get("response_timeout", 3600.0))
        answer = folder / "response.md"
        print(f"[vlcp file model] request {n} is in {folder}/prompt.md; write the reply to {answer}", flush=True)
        text = self._wait(answer, timeout)
        return _fill(model_response, f"file/{model}", text, _tokens(messages), 0, 0)

    @staticmethod
    def _wait(path: Path, timeout: float) -> str:
        deadline, last = time.monotonic() + timeout, None
        while time.monotonic() < deadline:
            if path.exists():
                text = path.read_text()
                if text and text == last:  # unchanged for one poll: the writer is done
                    return text
                last = text
            time.sleep(FILE_POLL_S)
        raise litellm.Timeout(message=f"no reply appeared in {path} within {timeout:g} s", model=f"file/{path.parent}",
                              llm_provider="file")


_HANDLERS: dict[str, CustomLLM] = {}


def register(litellm_module: Any) -> None:
    """Add the offline providers to ``litellm.custom_provider_map`` and price ``vlcp/*``."""
    if _HANDLERS:
        return
    _HANDLERS.update(vlcp=ScriptedProvider(), file=FileProvider())
    known = {entry["provider"] for entry in litellm_module.custom_provider_map}
    litellm_module.custom_provider_map += [
        {"provider": name, "custom_handler": handler} for name, handler in _HANDLERS.items() if name not in known
    ]
    sonnet = litellm_module.model_cost.get(TOKENIZER_MODEL, {})
    prices = {k: v for k, v in sonnet.items() if k.endswith(("_cost", "_per_token"))}
    litellm_module.register_model({"vlcp/scripted": {**prices, "litellm_provider": "vlcp", "mode": "chat"}})
