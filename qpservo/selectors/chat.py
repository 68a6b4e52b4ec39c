"""Chat clients for the LLM selector: OpenAI-compatible HTTP, recording, replay.

``ChatClient.complete(messages, seed=...) -> str`` either returns the reply text or
raises :class:`ChatError` with a ``kind`` (timeout, rate_limit, http, connection,
empty, replay) and a message that says what happened and what to check.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from qpservo.errors import QPServoError

ENV_BASE_URL = "QPSERVO_LLM_BASE_URL"
ENV_MODEL = "QPSERVO_LLM_MODEL"
ENV_API_KEY = "QPSERVO_LLM_API_KEY"
TRANSCRIPT_VERSION = 1


class ChatError(QPServoError, RuntimeError):
    """A chat request failed. kind: timeout | rate_limit | http | connection | empty | replay."""

    def __init__(self, kind: str, message: str, *, retry_after_s: float | None = None):
        super().__init__(message)
        self.kind = kind
        self.retry_after_s = retry_after_s


class ChatClient(Protocol):
    def complete(self, messages: list[dict[str, str]], *, seed: int = 0) -> str: ...


def _retry_after(exc: Any) -> float | None:
    resp = getattr(exc, "response", None)
    headers = getattr(resp, "headers", None) or {}
    try:
        return float(headers.get("retry-after"))
    except (TypeError, ValueError):
        return None


class OpenAIChat:
    """Any OpenAI-compatible chat endpoint (DeepSeek, Ollama, vLLM, ...) via ``openai``.

    base_url, model and api_key come from the arguments, else from the environment
    (QPSERVO_LLM_BASE_URL, QPSERVO_LLM_MODEL, QPSERVO_LLM_API_KEY). The client's own
    retries are off: the selector retries and reports every failure itself.
    """

    def __init__(
        self,
        *,
        base_url: str | None = None,
        model: str | None = None,
        api_key: str | None = None,
        timeout_s: float = 60.0,
        temperature: float = 0.0,
        max_tokens: int = 1500,
    ):
        self.base_url = base_url or os.environ.get(ENV_BASE_URL)
        self.model = model or os.environ.get(ENV_MODEL)
        key = api_key or os.environ.get(ENV_API_KEY) or "none"
        missing = [n for n, v in ((ENV_BASE_URL, self.base_url), (ENV_MODEL, self.model)) if not v]
        if missing:
            raise ChatError(
                "config",
                "llm selector: no "
                + " and no ".join(missing)
                + " (set selector.base_url/selector.model in the task file or the environment "
                "variables, e.g. QPSERVO_LLM_BASE_URL=http://localhost:11434/v1 for Ollama)",
            )
        import openai

        self.timeout_s = timeout_s
        self.temperature = temperature
        self.max_tokens = max_tokens
        self._openai = openai
        self._client = openai.OpenAI(
            base_url=self.base_url, api_key=key, timeout=timeout_s, max_retries=0
        )

    def complete(self, messages: list[dict[str, str]], *, seed: int = 0) -> str:
        oa = self._openai
        where = f"{self.base_url} (model {self.model})"
        try:
            resp = self._client.chat.completions.create(
                model=self.model,
                messages=messages,
                temperature=self.temperature,
                max_tokens=self.max_tokens,
                seed=seed,
            )
        except oa.APITimeoutError:
            raise ChatError(
                "timeout",
                f"no reply from {where} within {self.timeout_s:g} s "
                "(raise selector.timeout_s, or check the server)",
            ) from None
        except oa.RateLimitError as exc:
            ra = _retry_after(exc)
            raise ChatError(
                "rate_limit",
                f"rate limited by {where} (HTTP 429"
                + (f", retry after {ra:g} s" if ra is not None else "")
                + ")",
                retry_after_s=ra,
            ) from None
        except oa.APIStatusError as exc:
            body = str(getattr(exc, "message", exc))[:200]
            raise ChatError("http", f"HTTP {exc.status_code} from {where}: {body}") from None
        except oa.APIConnectionError as exc:
            raise ChatError(
                "connection", f"cannot reach {where}: {exc} (is the server running?)"
            ) from None
        choices = getattr(resp, "choices", None) or []
        text = choices[0].message.content if choices and choices[0].message else None
        if not text or not text.strip():
            raise ChatError("empty", f"empty reply from {where}")
        return text


@dataclass
class Transcript:
    """Requests and replies of one selection, in order (JSON, see ``save``)."""

    meta: dict[str, Any] = field(default_factory=dict)
    exchanges: list[dict[str, Any]] = field(default_factory=list)

    def save(self, path: str | Path) -> None:
        data = {"version": TRANSCRIPT_VERSION, "meta": self.meta, "exchanges": self.exchanges}
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(data, indent=2, ensure_ascii=False), encoding="utf-8")

    @classmethod
    def load(cls, path: str | Path) -> Transcript:
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ChatError("replay", f"transcript {path} does not exist") from None
        except json.JSONDecodeError as exc:
            raise ChatError("replay", f"transcript {path} is not JSON: {exc}") from None
        if not isinstance(data, dict) or data.get("version") != TRANSCRIPT_VERSION:
            raise ChatError(
                "replay", f"transcript {path}: expected a version {TRANSCRIPT_VERSION} transcript"
            )
        ex = data.get("exchanges")
        if not isinstance(ex, list):
            raise ChatError("replay", f"transcript {path}: 'exchanges' must be a list")
        return cls(meta=dict(data.get("meta") or {}), exchanges=ex)


class RecordingChat:
    """Wraps a client and records every exchange (errors too) into ``transcript``."""

    def __init__(self, inner: ChatClient, transcript: Transcript | None = None):
        self.inner = inner
        self.transcript = transcript if transcript is not None else Transcript()

    def complete(self, messages: list[dict[str, str]], *, seed: int = 0) -> str:
        entry: dict[str, Any] = {"request": {"messages": list(messages), "seed": seed}}
        try:
            reply = self.inner.complete(messages, seed=seed)
        except ChatError as exc:
            entry.update(reply=None, error={"kind": exc.kind, "message": str(exc)})
            self.transcript.exchanges.append(entry)
            raise
        entry.update(reply=reply, error=None)
        self.transcript.exchanges.append(entry)
        return reply


class ReplayChat:
    """Plays a transcript back in order. A request that differs from the recorded one
    is noted in ``mismatches`` (or raises, with ``strict=True``)."""

    def __init__(self, transcript: Transcript, *, strict: bool = False):
        self.transcript = transcript
        self.strict = strict
        self.index = 0
        self.mismatches: list[int] = []

    def complete(self, messages: list[dict[str, str]], *, seed: int = 0) -> str:
        if self.index >= len(self.transcript.exchanges):
            raise ChatError(
                "replay",
                f"transcript has only {len(self.transcript.exchanges)} exchanges; the "
                "selector asked for more (was it recorded for another task or images?)",
            )
        ex = self.transcript.exchanges[self.index]
        self.index += 1
        rec = (ex.get("request") or {}).get("messages")
        if rec is not None and rec != messages:
            self.mismatches.append(self.index - 1)
            if self.strict:
                raise ChatError(
                    "replay",
                    f"request {self.index - 1} differs from the transcript (different images, "
                    "candidates or prompts)",
                )
        err = ex.get("error")
        if err:
            raise ChatError(
                str(err.get("kind", "replay")), str(err.get("message", "recorded error"))
            )
        reply = ex.get("reply")
        if not isinstance(reply, str):
            raise ChatError("replay", f"exchange {self.index - 1} of the transcript has no reply")
        return reply
