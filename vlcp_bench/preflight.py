"""One small call per model before a sweep starts: a misconfigured model fails the run, not its episodes.

``vlcp/scripted`` is checked without a call (its options are validated); ``file/<dir>``
models (a person answers) and the expert or plug-ins are not called. Every other model
gets one tiny request with the sweep's options; an authentication, connection,
unknown-model or bad-option error becomes a :class:`PreflightError` with one line.
"""

from __future__ import annotations

from typing import Any

from vlcp_gym.errors import VLCPError

PREFLIGHT_MESSAGES = [{"role": "user", "content": "Reply with the single word OK."}]
PREFLIGHT_TIMEOUT_S = 60.0


class PreflightError(VLCPError, RuntimeError):
    """The model cannot be used as configured (the message says what to fix)."""


def preflight(model: str, llm_kwargs: dict[str, Any]) -> None:
    """Raise :class:`PreflightError` unless ``model`` answers (or validates) with ``llm_kwargs``."""
    from vlcp_bench.episode import EXPERT_MODEL, PLUGIN_PREFIX

    if model == EXPERT_MODEL or model.startswith((PLUGIN_PREFIX, "file/")):
        return
    if model.startswith("vlcp/"):
        from agents.scripted_errors import scripted_options

        if model not in ("vlcp/scripted", "vlcp/hold"):
            raise PreflightError(
                f"--model {model!r}: the embedded offline models are 'vlcp/scripted' (the scripted "
                "coder) and 'vlcp/hold' (a null model that holds still)"
            )
        try:
            scripted_options(llm_kwargs)
        except ValueError as err:
            raise PreflightError(f"--model vlcp/scripted: bad option: {err}") from None
        return
    from agents.llm import LiteLLMCoder, ModelCallError

    kwargs = {
        **llm_kwargs,
        "retries": 0,
        "max_tokens": 8,
        "timeout": min(float(llm_kwargs.get("timeout", PREFLIGHT_TIMEOUT_S)), PREFLIGHT_TIMEOUT_S),
    }
    try:
        LiteLLMCoder(model, **kwargs).complete(PREFLIGHT_MESSAGES)
    except ModelCallError as err:
        text = str(err).split(": ", 1)[-1]
        raise PreflightError(
            f"the preflight call to {model} failed, so no episode was run: {text[:400]}. "
            "Check the model name, the API key (environment variable), --api-base and the "
            "--llm-arg options."
        ) from None
    except (TypeError, ValueError) as err:
        raise PreflightError(f"--model {model}: {err}") from None
