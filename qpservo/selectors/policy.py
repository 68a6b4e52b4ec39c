"""The llm selector's per-prompt fallback policy and its errors.

Each part of a selection (``peg/left`` ... ``hole/right``, ``relations``) is asked
for on its own; a part whose prompt fails comes from the geometric selector, with the
reason kept (one line) for the report. ``selector.all_or_nothing`` or
``selector.fallback: fail`` re-raise instead; after an :class:`EndpointDown` the parts
not yet asked are not asked.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from qpservo.selectors.base import SelectionError
from qpservo.selectors.reply import one_line

log = logging.getLogger("qpservo.selectors")


class LLMFailure(SelectionError):
    """The LLM gave no usable answer within the retries (the message lists why)."""


class EndpointDown(LLMFailure):
    """The endpoint itself failed (unreachable, timing out, not a chat completion)."""


class FallbackPolicy:
    """Per-prompt fallback bookkeeping: which part came from where, and why."""

    def __init__(self, name: str, st: Any, notes: list[str]) -> None:
        self.name, self.st, self.notes = name, st, notes
        self.sources: dict[str, str] = {}
        self.reasons: list[str] = []
        self.down: str | None = None

    def attempt(self, part: str, what: str, ask: Callable[[], Any]) -> Any:
        """``ask()``'s answer, or None when this part falls back to the geometric one."""
        if self.down is None:
            try:
                out = ask()
                self.sources[part] = self.name
                return out
            except LLMFailure as exc:
                if self.st.fallback == "fail" or self.st.all_or_nothing:
                    raise
                if isinstance(exc, EndpointDown):
                    self.down = what
                reason = one_line(str(exc))
        else:
            reason = f"not asked: the endpoint failed at {self.down}"
        self.reasons.append(reason if reason.startswith(what) else f"{what}: {reason}")
        note = f"{what}: falling back to the geometric selector (selector.fallback: geometric)"
        log.warning(note)
        self.notes.append(note)
        self.sources[part] = "geometric"
        return None

    def backend(self) -> str:
        used = set(self.sources.values())
        if used == {"geometric"}:
            return "geometric"
        return self.name if used == {self.name} else f"{self.name}+geometric"
