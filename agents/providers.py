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
from collections.abc import Callable
from pathlib import Path
from typing import Any

import litellm
from litellm import CustomLLM, ModelResponse

from agents.scripted_coder import ScriptedCoder
from agents.scripted_errors import scripted_options

TOKENIZER_MODEL = "claude-sonnet-4-5"
"""Whose tokenizer and prices the offline usage numbers use."""
CACHE_TTL_S = 300.0
FILE_POLL_S = 0.1


IMAGE_PIXELS_PER_TOKEN = 750
"""Anthropic bills an image about width x height / 750 tokens."""
HOLD_REPLY = (
    "# control\n```python\nimport numpy as np\n\n\ndef control(obs, J):\n"
    '    return np.append(obs["arm_ctrl"], 1.0)  # hold still, hand open\n```'
)
"""``vlcp/hold``'s reply: a null model that always holds still (a floor for success and a fixed reply for cost)."""


def _image_tokens(block: dict) -> int:
    url = block.get("image_url", {}).get("url", "")
    png = base64.b64decode(url.split(",", 1)[-1][:64] + "==")[:24] if url.startswith("data:image/png") else b""
    if len(png) < 24 or png[12:16] != b"IHDR":
        return 0
    width, height = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")
    return -(-width * height // IMAGE_PIXELS_PER_TOKEN)


def _tokens(messages: list[dict]) -> int:
    """Prompt tokens as Claude bills them: text by litellm's tokenizer, images by their size."""
    if not messages:
        return 0
    text_only, images = [], 0
    for msg in messages:
        content = msg.get("content")
        if isinstance(content, list):
            images += sum(_image_tokens(b) for b in content if b.get("type") == "image_url")
            content = [b for b in content if b.get("type") != "image_url"]
        text_only.append({**msg, "content": content})
    return int(litellm.token_counter(model=TOKENIZER_MODEL, messages=text_only)) + images


LOOKBACK_BLOCKS = 20
"""A breakpoint reads the cache at itself or up to this many content blocks before it (Anthropic)."""
MIN_CACHEABLE_TOKENS = 1024
"""A shorter prefix is silently not cached (Anthropic's minimum for Sonnet-class models)."""
MAX_BREAKPOINTS = 4


class PrefixCache:
    """What Anthropic's prompt cache would hold, by its documented rules.

    Each ``cache_control`` breakpoint writes the request prefix up to its block (if that
    prefix has at least ``MIN_CACHEABLE_TOKENS``); a request reads the longest prefix
    that an earlier request wrote, found at a breakpoint or up to ``LOOKBACK_BLOCKS``
    block boundaries before one. More than ``MAX_BREAKPOINTS`` breakpoints is an error.
    Entries live ``ttl_s`` seconds, refreshed on every hit.
    """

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
        marks = [i for i, (_, marked, _) in enumerate(points) if marked]
        if len(marks) > MAX_BREAKPOINTS:
            raise ValueError(f"{len(marks)} cache_control breakpoints; a request may have at most {MAX_BREAKPOINTS}")
        live = {
            i
            for m in marks
            for i in range(max(0, m - LOOKBACK_BLOCKS), m + 1)
            if self._expiry.get(points[i][0], 0.0) > now
        }
        hit = max(live, default=None)
        cached = _tokens(points[hit][2]) if hit is not None else 0
        written = 0
        for i in marks:
            if hit is not None and i <= hit:
                self._expiry[points[i][0]] = now + self.ttl_s  # a hit refreshes what it covers
                continue
            size = _tokens(points[i][2])
            if size >= MIN_CACHEABLE_TOKENS:
                self._expiry[points[i][0]] = now + self.ttl_s
                written = size - cached
        if hit is not None:
            self._expiry[points[hit][0]] = now + self.ttl_s
        return cached, max(0, written)


def _fill(
    model_response: ModelResponse, model: str, text: str, prompt: int, cached: int, written: int
) -> ModelResponse:
    model_response.choices[0].message.content = text
    model_response.model = model
    completion = int(litellm.token_counter(model=TOKENIZER_MODEL, text=text))
    usage = litellm.Usage(
        prompt_tokens=prompt,
        completion_tokens=completion,
        total_tokens=prompt + completion,
        prompt_tokens_details={"cached_tokens": cached},
        cache_creation_input_tokens=written,
        cache_read_input_tokens=cached,
    )
    # litellm's ModelResponse declares no `usage` field: it is a pydantic extra that litellm's own
    # providers set the same way (and litellm.completion's callers read as response.usage).
    model_response.usage = usage  # type: ignore[attr-defined]
    return model_response


class _OfflineLLM(CustomLLM):
    """A provider whose reply is made on this machine: :meth:`answer` gives the text.

    ``completion`` has ``CustomLLM``'s full signature (litellm passes every argument by
    keyword); only ``model``, ``messages``, ``model_response`` and ``optional_params`` are used.
    """

    prefix = ""
    """The provider's name, the model's prefix (``vlcp``, ``file``)."""

    def answer(self, model: str, messages: list[dict], optional_params: dict[str, Any]) -> tuple[str, int, int]:
        """``(reply text, cached prompt tokens, cache-write tokens)`` for ``messages``."""
        raise NotImplementedError

    def completion(
        self,
        model: str,
        messages: list,
        api_base: str,
        custom_prompt_dict: dict,
        model_response: ModelResponse,
        print_verbose: Callable[..., Any],
        encoding: Any,
        api_key: Any,
        logging_obj: Any,
        optional_params: dict,
        acompletion: Any = None,
        litellm_params: Any = None,
        logger_fn: Any = None,
        headers: Any = None,
        timeout: Any = None,
        client: Any = None,
    ) -> ModelResponse:
        text, cached, written = self.answer(model, messages, optional_params or {})
        return _fill(model_response, f"{self.prefix}/{model}", text, _tokens(messages), cached, written)


class ScriptedProvider(_OfflineLLM):
    """``vlcp/scripted``: the embedded scripted coder as a litellm provider (``vlcp/hold``: the null model)."""

    prefix = "vlcp"

    def __init__(self) -> None:
        super().__init__()
        self.cache = PrefixCache()

    def answer(self, model: str, messages: list[dict], optional_params: dict[str, Any]) -> tuple[str, int, int]:
        try:
            errors, recover = scripted_options(optional_params)
        except ValueError as e:
            raise litellm.BadRequestError(
                message=f"vlcp/scripted: bad option: {e}", model=f"vlcp/{model}", llm_provider="vlcp"
            ) from e
        try:
            text = HOLD_REPLY if model == "hold" else ScriptedCoder(errors, recover=recover).reply(messages)
        except Exception as e:
            raise litellm.BadRequestError(
                message=f"the scripted coder cannot answer: {type(e).__name__}: {e}",
                model=f"vlcp/{model}",
                llm_provider="vlcp",
            ) from e
        cached, written = self.cache.account(messages)
        return text, cached, written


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


class FileProvider(_OfflineLLM):
    """``file/<dir>``: requests as folders, replies from ``response.md``."""

    prefix = "file"

    def answer(self, model: str, messages: list[dict], optional_params: dict[str, Any]) -> tuple[str, int, int]:
        root = Path(model).expanduser()
        root.mkdir(parents=True, exist_ok=True)
        n = 1 + max(
            (int(p.name.split("_")[1]) for p in root.glob("request_*") if p.name.split("_")[1].isdigit()), default=0
        )
        folder = root / f"request_{n:04d}"
        folder.mkdir()
        prompt, logged = _prompt_markdown(messages, folder)
        (folder / "prompt.md").write_text(prompt)
        (folder / "request.json").write_text(json.dumps({"messages": logged}, indent=1))
        timeout = float(optional_params.get("response_timeout", 3600.0))
        answer = folder / "response.md"
        print(f"[vlcp file model] request {n} is in {folder}/prompt.md; write the reply to {answer}", flush=True)
        return self._wait(answer, timeout), 0, 0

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
        raise litellm.Timeout(
            message=f"no reply appeared in {path} within {timeout:g} s",
            model=f"file/{path.parent}",
            llm_provider="file",
        )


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
    litellm_module.register_model(
        {f"vlcp/{name}": {**prices, "litellm_provider": "vlcp", "mode": "chat"} for name in ("scripted", "hold")}
    )
