"""Any OpenAI-compatible chat endpoint (Ollama, llama.cpp server, vLLM, ...) for local models.

The plan schema goes in ``response_format`` as ``json_schema`` where the server supports it. Servers that
reject it (HTTP 400/404/422 naming the response format) get ``json_object`` next, then a plain request;
the JSON is then extracted from the reply text (a fenced block or the first balanced object). The mode
that worked is remembered for the rest of the planner's life.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

from arrc_bt.plan import plan_schema
from arrc_bt.planners.base import PlannerError, PlanRequest
from arrc_bt.planners.llm import LLMPlanner, strict_body, tool_schema
from arrc_bt.prompt import Prompt

MODES = ("json_schema", "json_object", "plain")


class OpenAICompatPlanner(LLMPlanner):
    """Plans with a model behind an OpenAI-compatible ``/v1/chat/completions``.

    Args:
        llm_url: base URL, e.g. ``http://127.0.0.1:11434/v1`` (default ``$ARRC_LLM_URL``); ``base_url`` is
            accepted as another name for it.
        model: model name (default ``$ARRC_LLM_MODEL`` or ``"local"``).
        api_key: default ``$OPENAI_API_KEY`` or a placeholder (local servers rarely check it).
        timeout_s: the deadline of one plan call: every request, retry and re-prompt (see
            :mod:`arrc_bt.planners.llm`).
        max_retries: retries of transient errors (429, 5xx, a dropped connection), within the deadline.
        mode: ``json_schema``, ``json_object`` or ``plain``; None = try them in that order.
        temperature: 0 for repeatable plans.
    """

    name = "openai"

    def __init__(self, llm_url: str | None = None, model: str | None = None, api_key: str | None = None,
                 timeout_s: float = 120.0, max_retries: int = 1, mode: str | None = None, temperature: float = 0.0,
                 max_tokens: int = 4096, http_client: Any = None, base_url: str | None = None, **kwargs: Any):
        super().__init__(**kwargs)
        self.llm_url = llm_url or base_url or os.environ.get("ARRC_LLM_URL")
        self.model = model or os.environ.get("ARRC_LLM_MODEL") or "local"
        self.api_key = api_key or os.environ.get("OPENAI_API_KEY") or "unused"
        self.timeout_s = timeout_s
        self.max_retries = max_retries
        if mode is not None and mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.mode = mode
        self.temperature = temperature
        self.max_tokens = max_tokens
        self.http_client = http_client
        self._client: Any = None

    def client(self) -> Any:
        if self._client is None:
            if not self.llm_url:
                raise PlannerError("no model endpoint: pass --llm-url (e.g. http://127.0.0.1:11434/v1) "
                                   "or set ARRC_LLM_URL")
            import openai

            self._client = openai.OpenAI(base_url=self.llm_url, api_key=self.api_key, timeout=self.timeout_s,
                                         max_retries=self.max_retries, http_client=self.http_client)
        return self._client

    def conversation(self, prompt: Prompt, request: PlanRequest) -> Callable[[str | None], Any]:
        schema = tool_schema(plan_schema(request.config, for_llm=True))
        messages: list[dict[str, Any]] = [{"role": "system", "content": prompt.system},
                                          {"role": "user", "content": prompt.user}]

        def ask(feedback: str | None) -> Any:
            if feedback is not None:
                messages.append({"role": "user", "content": feedback})
            text = self._complete(messages, schema)
            messages.append({"role": "assistant", "content": text or "(empty)"})
            return text

        return ask

    def _formats(self, schema: dict[str, Any]) -> list[tuple[str, dict[str, Any] | None]]:
        table = {"json_schema": {"type": "json_schema",
                                 "json_schema": {"name": "plan", "schema": schema, "strict": False}},
                 "json_object": {"type": "json_object"}, "plain": None}
        modes = [self.mode] if self.mode else list(MODES)
        return [(m, table[m]) for m in modes]

    def _complete(self, messages: list[dict[str, Any]], schema: dict[str, Any]) -> str:
        import openai

        client = self.client()
        last: Exception | None = None
        for mode, fmt in self._formats(schema):
            kwargs: dict[str, Any] = {"model": self.model, "messages": messages, "temperature": self.temperature,
                                      "max_tokens": self.max_tokens}
            if fmt is not None:
                kwargs["response_format"] = fmt
            try:
                resp = self.send(self._request(client, kwargs), _transient,
                                 lambda: PlannerError(self.deadline_text(f"the model at {self.llm_url}")))
            except openai.APITimeoutError:
                raise PlannerError(self.deadline_text(f"the model at {self.llm_url}")) from None
            except openai.APIStatusError as exc:
                if fmt is not None and exc.status_code in (400, 404, 415, 422, 501) and not self.mode:
                    last = exc           # this server does not take this response_format: try the next
                    continue
                raise PlannerError(f"model endpoint error (HTTP {exc.status_code}: {_msg(exc)}) at "
                                   f"{self.llm_url}") from None
            except openai.APIConnectionError as exc:
                raise PlannerError(f"cannot reach the model endpoint {self.llm_url}: {exc}") from None
            except openai.APIError as exc:
                raise PlannerError(f"unusable response from {self.llm_url}: {exc}") from None
            except (ValueError, TypeError, KeyError, AttributeError, RecursionError) as exc:   # not a completion
                raise PlannerError(f"unusable response from {self.llm_url}: {type(exc).__name__}: {exc}") from None
            self.mode = mode
            return _text(resp)
        raise PlannerError(f"the model endpoint {self.llm_url} rejected every request format: {last}")

    def _request(self, client: Any, kwargs: dict[str, Any]) -> Callable[[float], Any]:
        """One chat completion with ``timeout`` seconds, its body read strictly."""
        def request(timeout: float) -> Any:
            raw = client.with_options(timeout=timeout, max_retries=0).chat.completions.with_raw_response.create(
                **kwargs)
            return strict_body(raw, f"the model endpoint {self.llm_url}")

        return request


def _transient(exc: Exception) -> bool:
    """Worth another try within the deadline: the connection dropped, rate limited, a 5xx."""
    import openai

    if isinstance(exc, openai.APITimeoutError):
        return False                      # it waited for the time left: none is
    if isinstance(exc, openai.APIConnectionError):
        return True
    return isinstance(exc, openai.APIStatusError) and (exc.status_code == 429 or exc.status_code >= 500)


def _msg(exc: Any) -> str:
    body = getattr(exc, "body", None)
    if isinstance(body, dict):
        err = body.get("error", body)
        if isinstance(err, dict) and err.get("message"):
            return str(err["message"])
        if isinstance(err, str):
            return err
    return str(getattr(exc, "message", exc))


def _text(resp: Any) -> str:
    choices = getattr(resp, "choices", None)
    if not isinstance(choices, list):
        raise PlannerError(f"the endpoint did not answer with a chat completion (got {str(resp)[:120]!r})")
    if not choices:
        return ""
    choice = choices[0]
    if getattr(choice, "finish_reason", None) == "content_filter":
        raise PlannerError("the model's answer was blocked by the server's content filter")
    msg = getattr(choice, "message", None)
    refusal = getattr(msg, "refusal", None)
    if refusal:
        raise PlannerError(f"the model refused to plan this instruction: {str(refusal)[:300]}")
    return str(getattr(msg, "content", None) or "")
