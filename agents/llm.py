"""Model calls through litellm, with retries on timeouts, rate limits and server errors.

litellm is imported lazily (it takes seconds): :func:`import_litellm` sets
``LITELLM_LOCAL_MODEL_COST_MAP`` first, so an offline process neither fetches the cost
map nor aborts at exit.

A sweep hands each :class:`LiteLLMCoder` two more things: ``cancel`` (a
``threading.Event``: when set, a waiting call or backoff gives up at once with
:class:`Cancelled`) and ``gate`` (a :class:`CallGate`: the sweep's budget and its
limits on concurrent calls and requests per minute, shared by all its processes). A
429's ``Retry-After`` (or ``retry-after-ms``) is waited out before the next attempt.
"""

from __future__ import annotations

import copy
import email.utils
import functools
import os
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

from vlcp_gym.errors import VLCPError

DEFAULT_MAX_TOKENS = 4096
DEFAULT_TIMEOUT_S = 300.0
RETRY_AFTER_MAX_S = 600.0
"""The longest ``Retry-After`` honoured; a longer one is cut to this."""


@functools.lru_cache(maxsize=64)
def count_tokens(text: str, model: str = "claude-sonnet-4-5") -> int:
    """Tokens of ``text`` by litellm's counter for ``model`` (cached: prefixes repeat)."""
    return int(import_litellm().token_counter(model=model, text=text))


def import_litellm():
    """litellm, configured for offline use (local cost map, no debug banners)."""
    os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
    import litellm

    litellm.suppress_debug_info = True
    from agents import providers  # registers the offline providers (vlcp/, file/)

    providers.register(litellm)
    return litellm


class ModelCallError(VLCPError, RuntimeError):
    """The model could not be reached or answered with an error after every retry."""

    def __init__(self, message: str, attempts: int, latency_s: float):
        super().__init__(message)
        self.attempts, self.latency_s = attempts, latency_s


class Cancelled(Exception):
    """The sweep stopped this call or episode (a signal, or its budget); nothing about the model is implied."""

    def __init__(self, reason: str = "cancelled"):
        super().__init__(reason)
        self.reason = reason


class BudgetExhausted(Cancelled):
    """The sweep's ``--max-cost`` or ``--max-calls`` is spent: the call was not made."""


class CallGate(Protocol):
    """The sweep's budget and provider limits, around every model call of every episode.

    ``acquire`` once per call, before its first attempt (it reserves the call against
    ``--max-calls``, raises :class:`BudgetExhausted` when the budget is spent, and
    waits for a concurrent-call slot); ``pace`` before every attempt (requests per
    minute); ``release`` after the call with its usage (``None`` when it failed). Waits
    give up with :class:`Cancelled` when ``cancel`` is set.
    """

    def acquire(self, cancel: threading.Event | None) -> None: ...

    def pace(self, cancel: threading.Event | None) -> None: ...

    def release(self, usage: CallUsage | None) -> None: ...


def retry_after_s(error: BaseException) -> float | None:
    """The wait a rate-limit error asks for (``retry-after-ms`` or ``Retry-After``: seconds or an HTTP date)."""
    headers: Any = None
    for source in (getattr(error, "response", None), error):
        for name in ("headers", "litellm_response_headers"):
            try:
                candidate = getattr(source, name, None)
            except Exception:  # noqa: BLE001 - a response without a request raises on some attributes
                candidate = None
            if candidate:
                headers = candidate
                break
        if headers:
            break
    if not headers:
        return None
    lowered = {str(k).lower(): str(v) for k, v in dict(headers).items()}
    try:
        if "retry-after-ms" in lowered:
            return max(0.0, float(lowered["retry-after-ms"]) / 1000.0)
        if "retry-after" in lowered:
            value = lowered["retry-after"].strip()
            try:
                return max(0.0, float(value))
            except ValueError:
                when = email.utils.parsedate_to_datetime(value)
                return max(0.0, when.timestamp() - time.time())
    except (TypeError, ValueError, OverflowError):
        return None
    return None


@dataclass
class CallUsage:
    """Counts of one model call (tokens from the provider's usage, cost from litellm's prices)."""

    prompt_tokens: int = 0
    cached_tokens: int = 0
    cache_creation_tokens: int = 0
    output_tokens: int = 0
    latency_s: float = 0.0
    cost_usd: float | None = None
    attempts: int = 1

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class UsageTotals:
    """Sums over an episode's calls; ``failed_calls`` ran out of retries."""

    calls: int = 0
    failed_calls: int = 0
    retries: int = 0
    prompt_tokens: int = 0
    cached_tokens: int = 0
    cache_creation_tokens: int = 0
    output_tokens: int = 0
    latency_s: float = 0.0
    cost_usd: float = 0.0
    cost_known: bool = True

    def add(self, usage: CallUsage | None, failed: bool = False, attempts: int = 1, latency_s: float = 0.0) -> None:
        self.calls += 1
        if failed or usage is None:
            self.failed_calls += 1
            self.retries += max(0, attempts - 1)
            self.latency_s += latency_s
            return
        self.retries += usage.attempts - 1
        self.prompt_tokens += usage.prompt_tokens
        self.cached_tokens += usage.cached_tokens
        self.cache_creation_tokens += usage.cache_creation_tokens
        self.output_tokens += usage.output_tokens
        self.latency_s += usage.latency_s
        if usage.cost_usd is None:
            self.cost_known = False
        else:
            self.cost_usd += usage.cost_usd

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class ModelReply:
    """The text a model answered and what the call cost."""

    text: str
    usage: CallUsage = field(default_factory=CallUsage)
    model: str = ""


def usage_of(response: Any, litellm: Any, latency_s: float, attempts: int) -> CallUsage:
    usage = getattr(response, "usage", None)
    details = getattr(usage, "prompt_tokens_details", None)
    try:
        cost = float(litellm.completion_cost(completion_response=response))
    except Exception:  # noqa: BLE001 - a model without a price (local server) has no cost
        cost = None
    return CallUsage(
        prompt_tokens=int(getattr(usage, "prompt_tokens", 0) or 0),
        cached_tokens=int(getattr(details, "cached_tokens", 0) or 0),
        cache_creation_tokens=int(getattr(usage, "cache_creation_input_tokens", 0) or 0),
        output_tokens=int(getattr(usage, "completion_tokens", 0) or 0),
        latency_s=latency_s,
        cost_usd=cost,
        attempts=attempts,
    )


class LiteLLMCoder:
    """A coder that sends the messages to ``model`` through litellm.

    Args:
        model: any litellm model string (``anthropic/claude-sonnet-4-5``, ``openai/gpt-4o``,
            ``openai/<name>`` with ``api_base`` for a local server, ``vlcp/scripted``...).
        retries: extra attempts after a timeout, rate limit (429), server error (5xx) or
            connection error; none after other errors (bad request, authentication).
        backoff_s: first wait between attempts, doubled each time up to ``backoff_max_s``.
        timeout: seconds per attempt.
        cancel: a ``threading.Event``; once set, the call (its wait for the reply, a
            backoff, a gate) ends at once with :class:`Cancelled`.
        gate: the sweep's :class:`CallGate` (budget, concurrent calls, requests per minute).
        **kwargs: passed to ``litellm.completion`` (``api_base``, ``api_key``, ``temperature``...).
    """

    def __init__(
        self,
        model: str,
        retries: int = 4,
        backoff_s: float = 2.0,
        backoff_max_s: float = 60.0,
        timeout: float = DEFAULT_TIMEOUT_S,
        cancel: threading.Event | None = None,
        gate: CallGate | None = None,
        **kwargs: Any,
    ):
        if retries < 0 or backoff_s < 0:
            raise ValueError(f"retries and backoff_s must be >= 0; got {retries}, {backoff_s}")
        self.model = model
        self.cancel, self.gate = cancel, gate
        self.retries, self.backoff_s, self.backoff_max_s = retries, backoff_s, backoff_max_s
        self.timeout = timeout
        self.kwargs = {"max_tokens": DEFAULT_MAX_TOKENS, **kwargs}

    def __deepcopy__(self, memo: dict) -> LiteLLMCoder:
        """A copy (``RecordConstructorArgs`` makes one) shares ``cancel`` and ``gate``: they are the sweep's handles."""
        clone = copy.copy(self)
        clone.kwargs = copy.deepcopy(self.kwargs, memo)
        return clone

    @property
    def name(self) -> str:
        return self.model

    def request_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of every call (log them redacted)."""
        return {"model": self.model, "timeout": self.timeout, **self.kwargs}

    def complete(self, messages: list[dict]) -> ModelReply:
        litellm = import_litellm()
        gate, usage = self.gate, None
        if gate is not None:
            gate.acquire(self.cancel)
        try:
            reply = self._attempts(litellm, messages)
            usage = reply.usage
            return reply
        finally:
            if gate is not None:
                gate.release(usage)

    def _attempts(self, litellm: Any, messages: list[dict]) -> ModelReply:
        retryable = (
            litellm.Timeout,
            litellm.RateLimitError,
            litellm.InternalServerError,
            litellm.ServiceUnavailableError,
            litellm.APIConnectionError,
            litellm.BadGatewayError,
        )
        t0 = time.perf_counter()
        errors = []
        for attempt in range(1, self.retries + 2):
            if self.gate is not None:
                self.gate.pace(self.cancel)
            try:
                response = self._call(litellm, messages)
            except retryable as e:
                errors.append(f"attempt {attempt}: {type(e).__name__}: {str(e)[:300]}")
                if attempt <= self.retries:
                    wait = min(self.backoff_max_s, self.backoff_s * 2 ** (attempt - 1))
                    asked = retry_after_s(e) if isinstance(e, litellm.RateLimitError) else None
                    if asked is not None:  # the provider says when: no sooner (and no needless later)
                        wait = min(asked, RETRY_AFTER_MAX_S)
                    self._sleep(wait)
                continue
            except Cancelled:
                raise
            except Exception as e:  # noqa: BLE001 - not retryable: report at once
                errors.append(f"attempt {attempt}: {type(e).__name__}: {str(e)[:300]}")
                break
            latency = time.perf_counter() - t0
            text = response.choices[0].message.content or ""
            return ModelReply(text, usage_of(response, litellm, latency, attempt), self.model)
        latency = time.perf_counter() - t0
        raise ModelCallError(
            f"the call to {self.model} failed after {len(errors)} attempt(s): " + " | ".join(errors),
            attempts=len(errors),
            latency_s=latency,
        )

    def _sleep(self, seconds: float) -> None:
        if self.cancel is None:
            time.sleep(seconds)
        elif self.cancel.wait(seconds):
            raise Cancelled("the sweep was stopped during a backoff")

    def _call(self, litellm: Any, messages: list[dict]) -> Any:
        """One ``litellm.completion``; with ``cancel``, it runs in a helper thread so that a stop ends the wait."""
        kwargs = dict(
            model=self.model, messages=messages, timeout=self.timeout, num_retries=0, max_retries=0, **self.kwargs
        )
        cancel = self.cancel
        if cancel is None:
            return litellm.completion(**kwargs)
        if cancel.is_set():
            raise Cancelled("the sweep was stopped before a model call")
        box: dict[str, Any] = {}
        done = threading.Event()

        def call() -> None:
            try:
                box["response"] = litellm.completion(**kwargs)
            except BaseException as e:  # noqa: BLE001 - handed to the waiting thread
                box["error"] = e
            done.set()

        threading.Thread(target=call, name="model-call", daemon=True).start()
        while not done.wait(0.1):  # the reply, or the stop (the abandoned call ends with its process)
            if cancel.is_set():
                raise Cancelled("the sweep was stopped during a model call")
        if "error" in box:
            raise box["error"]
        return box["response"]
