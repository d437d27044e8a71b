"""Claude through the Anthropic Messages API, with the plan forced into the schema by a tool.

The plan schema (``plan_schema(cfg, for_llm=True)``) is the ``input_schema`` of one tool, ``submit_plan``,
and ``tool_choice`` forces Claude to call it, so the answer arrives as structured JSON. A re-prompt
answers that tool call with a ``tool_result`` marked as an error carrying the validator's messages, which
is how the API expects a rejected tool call to be reported.

The key comes from ``ANTHROPIC_API_KEY`` and the endpoint from ``ANTHROPIC_BASE_URL`` (the SDK reads both);
``model``, ``timeout_s`` (one deadline for the whole plan) and ``max_retries`` are options. API errors,
overload (HTTP 529), timeouts and refusals surface as :class:`~arrc_bt.planners.base.PlannerError` with a
reason a user can act on.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from typing import Any

from arrc_bt.plan import plan_schema
from arrc_bt.planners.base import PlannerError, PlanRequest
from arrc_bt.planners.llm import LLMPlanner, strict_body, tool_schema
from arrc_bt.prompt import Prompt

DEFAULT_MODEL = "claude-sonnet-4-5"
TOOL_NAME = "submit_plan"
_OFFICIAL = "https://api.anthropic.com"


class AnthropicPlanner(LLMPlanner):
    """Plans with Claude.

    Args:
        model: model name (default ``$ARRC_ANTHROPIC_MODEL`` or :data:`DEFAULT_MODEL`).
        timeout_s: the deadline of one plan call: every request, retry and re-prompt (see
            :mod:`arrc_bt.planners.llm`).
        max_retries: retries of transient errors (429, 5xx, 529, a dropped connection), within the deadline.
        max_tokens: answer budget.
        api_key / base_url: override the environment.
        http_client: an ``httpx2.Client`` (tests pass one with a mock transport).
        client: a ready ``anthropic.Anthropic`` (overrides everything above but ``model``).
    """

    name = "anthropic"

    def __init__(self, model: str | None = None, timeout_s: float = 60.0, max_retries: int = 2,
                 max_tokens: int = 4096, api_key: str | None = None, base_url: str | None = None,
                 http_client: Any = None, client: Any = None, **kwargs: Any):
        super().__init__(**kwargs)
        self.model = model or os.environ.get("ARRC_ANTHROPIC_MODEL") or DEFAULT_MODEL
        self.timeout_s = timeout_s
        self.max_retries = max_retries
        self.max_tokens = max_tokens
        self.api_key = api_key
        self.base_url = base_url
        self.http_client = http_client
        self._client = client

    def client(self) -> Any:
        if self._client is None:
            import anthropic

            base = self.base_url or os.environ.get("ANTHROPIC_BASE_URL")
            key = self.api_key or os.environ.get("ANTHROPIC_API_KEY")
            if not key:
                if not base or base.rstrip("/") == _OFFICIAL:
                    raise PlannerError("ANTHROPIC_API_KEY is not set: export it, or use --planner offline")
                key = "unused"   # a local proxy or test server behind ANTHROPIC_BASE_URL may not check keys
            self._client = anthropic.Anthropic(api_key=key, base_url=base, timeout=self.timeout_s,
                                               max_retries=self.max_retries, http_client=self.http_client)
        return self._client

    def conversation(self, prompt: Prompt, request: PlanRequest) -> Callable[[str | None], Any]:
        tool = {"name": TOOL_NAME,
                "description": "Submit the robot plan. The input must follow the plan schema exactly.",
                "input_schema": tool_schema(plan_schema(request.config, for_llm=True))}
        messages: list[dict[str, Any]] = [{"role": "user", "content": prompt.user}]
        pending: dict[str, Any] = {}

        def ask(feedback: str | None) -> Any:
            if feedback is not None:
                if pending.get("tool_id"):
                    messages.append({"role": "user", "content": [
                        {"type": "tool_result", "tool_use_id": pending["tool_id"], "is_error": True,
                         "content": feedback}]})
                else:
                    messages.append({"role": "user", "content": feedback})
            resp = self._create(prompt.system, messages, tool)
            answer, tool_id, content = _read(resp)
            pending["tool_id"] = tool_id
            messages.append({"role": "assistant", "content": content or [{"type": "text", "text": "(empty)"}]})
            return answer

        return ask

    def _create(self, system: str, messages: list[dict[str, Any]], tool: dict[str, Any]) -> Any:
        import anthropic

        client = self.client()
        where = f"the Anthropic API at {client.base_url}"

        def request(timeout: float) -> Any:
            raw = client.with_options(timeout=timeout, max_retries=0).messages.with_raw_response.create(
                model=self.model, max_tokens=self.max_tokens, system=system, messages=messages, tools=[tool],
                tool_choice={"type": "tool", "name": TOOL_NAME})
            return strict_body(raw, where)

        try:
            return self.send(request, _transient, lambda: PlannerError(self.deadline_text("Claude")))
        except anthropic.APITimeoutError:
            raise PlannerError(self.deadline_text("Claude")) from None
        except anthropic.OverloadedError as exc:
            raise PlannerError(f"Claude is overloaded (HTTP 529: {_msg(exc)}); try again later "
                               "or use --planner offline") from None
        except anthropic.AuthenticationError as exc:
            raise PlannerError(f"the Anthropic API rejected the key (HTTP 401: {_msg(exc)}); "
                               "check ANTHROPIC_API_KEY") from None
        except anthropic.RateLimitError as exc:
            raise PlannerError(f"rate limited by the Anthropic API (HTTP 429: {_msg(exc)}); try again later") \
                from None
        except anthropic.APIStatusError as exc:
            raise PlannerError(f"Anthropic API error (HTTP {exc.status_code}: {_msg(exc)})") from None
        except anthropic.APIConnectionError as exc:
            raise PlannerError(f"cannot reach the Anthropic API at {client.base_url}: {exc}") from None
        except anthropic.APIError as exc:     # e.g. a body the SDK cannot read
            raise PlannerError(f"unusable response from the Anthropic API: {exc}") from None
        except (ValueError, TypeError, KeyError, AttributeError, RecursionError) as exc:   # not a message at all
            raise PlannerError(f"unusable response from {where}: {type(exc).__name__}: {exc}") from None


def _transient(exc: Exception) -> bool:
    """Worth another try within the deadline: the connection dropped, rate limited, overloaded, a 5xx."""
    import anthropic

    if isinstance(exc, anthropic.APITimeoutError):
        return False                      # it waited for the time left: none is
    if isinstance(exc, anthropic.APIConnectionError):
        return True
    return isinstance(exc, anthropic.APIStatusError) and (exc.status_code == 429 or exc.status_code >= 500)


def _msg(exc: Any) -> str:
    body = getattr(exc, "body", None)
    if isinstance(body, dict):
        err = body.get("error")
        if isinstance(err, dict) and err.get("message"):
            return str(err["message"])
    return str(getattr(exc, "message", exc))


def _read(resp: Any) -> tuple[Any, str | None, list[dict[str, Any]]]:
    """(answer for the validator, id of our tool call or None, assistant content to keep in the conversation).

    A refusal is an error, not an invalid plan: re-prompting a refusal would only argue with it.
    """
    stop = getattr(resp, "stop_reason", None)
    raw_blocks = getattr(resp, "content", None)
    if not isinstance(raw_blocks, list):
        raise PlannerError(f"the endpoint did not answer with a Messages API message (got {str(resp)[:120]!r})")
    blocks = list(raw_blocks)
    texts, content, answer, tool_id = [], [], None, None
    other: tuple[Any, str] | None = None
    for b in blocks:
        kind = getattr(b, "type", None)
        if kind == "tool_use":
            content.append({"type": "tool_use", "id": str(b.id), "name": str(b.name),
                            "input": b.input if isinstance(b.input, dict) else {}})
            if b.name == TOOL_NAME and answer is None:
                answer, tool_id = b.input, str(b.id)
            elif other is None:
                other = (b.input, str(b.id))   # a call of some other tool: still only data to validate
        elif kind == "text":
            texts.append(str(b.text))
            content.append({"type": "text", "text": str(b.text)})
    if stop == "refusal":
        why = " ".join(texts).strip()
        raise PlannerError("Claude refused to plan this instruction" + (f": {why[:300]}" if why else ""))
    if answer is None and other is not None:
        answer, tool_id = other
    if answer is None:
        answer = "\n".join(texts)
    elif isinstance(answer, str):
        pass                                  # a tool input that arrived as text: the validator parses it
    elif not isinstance(answer, dict):
        answer = json.dumps(answer)
    return answer, tool_id, content
