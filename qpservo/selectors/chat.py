"""Chat clients for the LLM selector: OpenAI-compatible HTTP, recording, replay.

``ChatClient.complete(messages, seed=...) -> str`` either returns the reply text or
raises :class:`ChatError` with a ``kind`` (timeout, rate_limit, http, connection,
bad_body, empty, config, replay) and a one-line message that says what happened and
what to check. ``schema`` (a ``response_format`` value, see
:mod:`qpservo.selectors.schema`) asks for structured output where the server has it.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from qpservo.errors import QPServoError

ENV_BASE_URL = "QPSERVO_LLM_BASE_URL"
ENV_MODEL = "QPSERVO_LLM_MODEL"
ENV_API_KEY = "QPSERVO_LLM_API_KEY"
TRANSCRIPT_VERSION = 1

log = logging.getLogger("qpservo.selectors")


class ChatError(QPServoError, RuntimeError):
    """A chat request failed.

    kind: timeout | rate_limit | http | connection | bad_body | empty | config | replay.
    The message is one line: what happened, where, what to check."""

    def __init__(
        self,
        kind: str,
        message: str,
        *,
        retry_after_s: float | None = None,
        status: int | None = None,
    ):
        super().__init__(" ".join(str(message).split()))
        self.kind = kind
        self.retry_after_s = retry_after_s
        self.status = status  # the HTTP status, where there was one

    @property
    def transport(self) -> bool:
        """The endpoint failed (rather than the model's answer): asking again elsewhere
        in the same selection is unlikely to help."""
        return self.kind in ("timeout", "connection", "bad_body", "http")


class ChatClient(Protocol):
    def complete(
        self, messages: list[dict[str, Any]], *, seed: int = 0, schema: dict | None = None
    ) -> str: ...


def _retry_after(exc: Any) -> float | None:
    resp = getattr(exc, "response", None)
    headers = getattr(resp, "headers", None) or {}
    try:
        return float(headers.get("retry-after") or "")
    except (TypeError, ValueError):
        return None


def _snippet(text: str, n: int = 200) -> str:
    return repr(" ".join(text[:n].split()))


def read_completion(status: int, content_type: str, body: str, where: str) -> str:
    """The answer text of a chat-completion HTTP body, or ChatError(kind='bad_body' or
    'empty') naming the status, the content type and the body's first 200 characters.

    The reasoning some servers return beside the answer (``reasoning_content``,
    ``reasoning``) is dropped: only ``content`` is the answer."""
    head = f"HTTP {status} from {where} ({content_type or 'no content type'})"
    try:
        data = json.loads(body)
    except (ValueError, RecursionError):
        raise ChatError("bad_body", f"{head} is not JSON: {_snippet(body)}") from None
    if not isinstance(data, dict):
        raise ChatError("bad_body", f"{head} is JSON but not an object: {_snippet(body)}")
    if "error" in data and not data.get("choices"):
        err = data["error"]
        msg = err.get("message", err) if isinstance(err, dict) else err
        raise ChatError("bad_body", f"{head} carries an error: {_snippet(str(msg))}")
    choices = data.get("choices")
    if not isinstance(choices, list) or not choices or not isinstance(choices[0], dict):
        raise ChatError("bad_body", f"{head} has no 'choices': {_snippet(body)}")
    msg = choices[0].get("message")
    if not isinstance(msg, dict):
        raise ChatError("bad_body", f"{head} has no choices[0].message: {_snippet(body)}")
    text = msg.get("content")
    if isinstance(text, list):  # content parts
        text = "".join(p.get("text", "") for p in text if isinstance(p, dict))
    if text is not None and not isinstance(text, str):
        raise ChatError("bad_body", f"{head}: message content is not text: {_snippet(body)}")
    if not text or not text.strip():
        reasoning = msg.get("reasoning_content") or msg.get("reasoning") or ""
        why = choices[0].get("finish_reason")
        extra = (
            f" ({len(str(reasoning))} characters of reasoning but no answer: raise "
            "selector.max_tokens)"
            if reasoning
            else ""
        )
        raise ChatError("empty", f"empty answer from {where} (finish_reason {why}){extra}")
    return text


class OpenAIChat:
    """Any OpenAI-compatible chat endpoint (DeepSeek, Ollama, vLLM, ...) via ``openai``.

    base_url, model and api_key come from the arguments, else from the environment
    (QPSERVO_LLM_BASE_URL, QPSERVO_LLM_MODEL, QPSERVO_LLM_API_KEY). The client's own
    retries are off: the selector retries and reports every failure itself. The HTTP
    body is read here (not by the client), so a body that is not a chat completion
    (an HTML error page, truncated JSON) is a ChatError that says what arrived.

    structured: 'auto' sends ``response_format`` json_schema when a schema is given and
    drops it for the rest of the session once the server refuses it (HTTP 400, 404,
    415, 422, 501); 'on' always sends it; 'off' never does.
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
        structured: str = "auto",
    ):
        self.base_url = base_url or os.environ.get(ENV_BASE_URL)
        self.model = model or os.environ.get(ENV_MODEL)
        self._key = api_key or os.environ.get(ENV_API_KEY) or "none"
        missing = [n for n, v in ((ENV_BASE_URL, self.base_url), (ENV_MODEL, self.model)) if not v]
        if missing:
            raise ChatError(
                "config",
                "llm selector: no "
                + " and no ".join(missing)
                + " (set selector.base_url/selector.model in the task file or the environment "
                "variables, e.g. QPSERVO_LLM_BASE_URL=http://localhost:11434/v1 for Ollama)",
            )
        if structured not in ("auto", "on", "off"):
            raise ChatError(
                "config", f"selector.structured must be auto, on or off, not {structured!r}"
            )
        import openai

        self.timeout_s = timeout_s
        self.temperature = temperature
        self.max_tokens = max_tokens
        self.structured = structured
        self.structured_refused: str | None = None  # why 'auto' stopped sending schemas
        self.where = f"{self.base_url} (model {self.model})"
        self._openai = openai
        self._client = openai.OpenAI(
            base_url=self.base_url, api_key=self._key, timeout=timeout_s, max_retries=0
        )

    def check(self, timeout_s: float) -> str:
        """Health check: GET ``<base_url>/models`` within ``timeout_s``. Returns a one-line
        status; raises ChatError when the endpoint cannot be reached or refuses the key."""
        return check_endpoint(str(self.base_url), self._key, self.model, timeout_s=timeout_s)

    def complete(
        self, messages: list[dict[str, Any]], *, seed: int = 0, schema: dict | None = None
    ) -> str:
        use = schema is not None and (
            self.structured == "on" or (self.structured == "auto" and not self.structured_refused)
        )
        try:
            return self._post(messages, seed, schema if use else None)
        except ChatError as exc:
            code = exc.status
            if not (use and self.structured == "auto" and code in (400, 404, 415, 422, 501)):
                raise
            self.structured_refused = f"the server refused response_format (HTTP {code})"
            log.warning(
                "%s: %s; asking without it from now on", self.where, self.structured_refused
            )
            return self._post(messages, seed, None)

    def _post(self, messages: list[dict[str, Any]], seed: int, schema: dict | None) -> str:
        oa = self._openai
        where = self.where
        extra: dict[str, Any] = {}
        if schema is not None:
            extra["response_format"] = schema
        try:
            raw = self._client.chat.completions.with_raw_response.create(
                model=self.model,  # type: ignore[arg-type]  # any server's model name
                messages=messages,  # type: ignore[arg-type]  # plain dicts, as the API takes
                temperature=self.temperature,
                max_tokens=self.max_tokens,
                seed=seed,
                **extra,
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
            resp = exc.response
            ctype = resp.headers.get("content-type", "no content type")
            raise ChatError(
                "http",
                f"HTTP {exc.status_code} from {where} ({ctype}): {_snippet(resp.text)}",
                status=exc.status_code,
            ) from None
        except oa.APIConnectionError as exc:
            raise ChatError(
                "connection", f"cannot reach {where}: {exc} (is the server running?)"
            ) from None
        except oa.APIError as exc:  # anything else the client raises
            raise ChatError("bad_body", f"{where}: {type(exc).__name__}: {exc}") from None
        ctype = raw.headers.get("content-type", "")
        return read_completion(raw.status_code, ctype, raw.text, where)


def check_endpoint(base_url: str, api_key: str, model: str | None, *, timeout_s: float) -> str:
    """GET ``<base_url>/models`` (OpenAI, vLLM, Ollama and DeepSeek all serve it) within
    ``timeout_s``. A 404/405 (no models list) still proves the server answers. Raises
    ChatError(kind 'connection', 'timeout' or 'http') otherwise."""
    import urllib.error
    import urllib.request

    url = base_url.rstrip("/") + "/models"
    req = urllib.request.Request(url, headers={"Authorization": f"Bearer {api_key}"})
    t0 = time.perf_counter()
    try:
        with urllib.request.urlopen(req, timeout=timeout_s) as resp:
            body = resp.read(200_000).decode("utf-8", "replace")
    except urllib.error.HTTPError as exc:
        if exc.code in (401, 403):
            raise ChatError(
                "http", f"{url} refuses the API key (HTTP {exc.code}); check {ENV_API_KEY}"
            ) from None
        if exc.code in (502, 503, 504):
            raise ChatError(
                "http", f"health check {url}: HTTP {exc.code} (the server behind it is down?)"
            ) from None
        return f"{base_url} answers (no models list, HTTP {exc.code})"
    except TimeoutError:
        raise ChatError(
            "timeout",
            f"health check: no answer from {url} within {timeout_s:g} s "
            "(raise selector.health_timeout_s, or check the server)",
        ) from None
    except (urllib.error.URLError, OSError) as exc:
        reason = getattr(exc, "reason", exc)
        if isinstance(reason, TimeoutError):
            raise ChatError(
                "timeout",
                f"health check: no answer from {url} within {timeout_s:g} s (check the server)",
            ) from None
        raise ChatError(
            "connection", f"health check: cannot reach {url}: {reason} (is the server running?)"
        ) from None
    dt = time.perf_counter() - t0
    names: list[str] = []
    try:
        names = [str(m.get("id")) for m in json.loads(body).get("data", [])]
    except (ValueError, AttributeError, TypeError):
        pass
    note = ""
    if names and model and model not in names:
        note = f"; model {model!r} is not in its list ({', '.join(names[:5])})"
    return f"{base_url} answered in {dt:.2f} s{note}"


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
    """Wraps a client and records every exchange (errors too) into ``transcript``.

    Image parts are kept as ``sha256:<hex>`` digests (see ``vision.digest_images``)."""

    def __init__(self, inner: ChatClient, transcript: Transcript | None = None):
        self.inner = inner
        self.transcript = transcript if transcript is not None else Transcript()

    def check(self, timeout_s: float) -> str | None:
        check = getattr(self.inner, "check", None)
        return check(timeout_s) if check is not None else None

    def complete(
        self, messages: list[dict[str, Any]], *, seed: int = 0, schema: dict | None = None
    ) -> str:
        from qpservo.selectors.vision import digest_images

        entry: dict[str, Any] = {"request": {"messages": digest_images(messages), "seed": seed}}
        if schema is not None:
            entry["request"]["schema"] = (schema.get("json_schema") or {}).get("name")
        try:
            reply = self.inner.complete(messages, seed=seed, schema=schema)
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

    def complete(
        self, messages: list[dict[str, Any]], *, seed: int = 0, schema: dict | None = None
    ) -> str:
        from qpservo.selectors.vision import digest_images

        if self.index >= len(self.transcript.exchanges):
            raise ChatError(
                "replay",
                f"transcript has only {len(self.transcript.exchanges)} exchanges; the "
                "selector asked for more (was it recorded for another task or images?)",
            )
        ex = self.transcript.exchanges[self.index]
        self.index += 1
        rec = (ex.get("request") or {}).get("messages")
        if rec is not None and rec != digest_images(messages):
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
