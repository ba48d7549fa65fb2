"""How other agents plug into the VLCP loop: the :class:`Coder` protocol.

A coder turns the messages of one replan into a reply under the output contract
(``agents/reply.py``). :class:`ReplanWrapper` runs any coder; a litellm model string
becomes a :class:`~agents.llm.LiteLLMCoder`. An agent that acts per step instead
implements :class:`agents.policy.Policy` and runs with ``run_policy_episode``.

A minimal coder::

    class HoldStill:
        name = "hold-still"
        def complete(self, messages):
            return ModelReply("# control\\n```python\\nfrom skills.motion import hold\\n"
                              "def control(obs, J):\\n    return hold(obs['arm_ctrl'])\\n```")
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from agents.llm import LiteLLMCoder, ModelReply


@runtime_checkable
class Coder(Protocol):
    """Writes control code: ``complete(messages) -> ModelReply``.

    ``messages`` are chat messages in OpenAI form: a system message with the text blocks
    A, B, C, then (user, assistant) history pairs, then the live user turn whose content
    holds text blocks and ``image_url`` data-URL blocks. Raise
    :class:`agents.llm.ModelCallError` when no reply can be had.
    """

    @property
    def name(self) -> str: ...

    def complete(self, messages: list[dict]) -> ModelReply: ...


OFFLINE_PREFIXES = ("vlcp/", "file/")
"""Model strings served in this process by :mod:`agents.providers`."""


def make_coder(model: str | Coder, **kwargs: Any) -> Coder:
    """``model`` itself when it is a coder, else a :class:`LiteLLMCoder` for the model string."""
    if isinstance(model, str):
        if model.startswith(OFFLINE_PREFIXES):
            kwargs.setdefault("retries", 0)  # a local provider's error is deterministic: retrying only waits
        return LiteLLMCoder(model, **kwargs)
    if kwargs:
        raise TypeError(f"keyword arguments {sorted(kwargs)} apply to litellm model strings, not to {model!r}")
    if not isinstance(model, Coder):
        raise TypeError(f"model must be a litellm model string or a Coder (name, complete(messages)); got {model!r}")
    return model
