"""The LLM selector: prompts from ``prompts/``, safe parsing, strict validation.

Conversation per selection (the paper's appendix, in two steps):

0. a health check of the endpoint (its models list, ``selector.health_timeout_s``):
   a dead endpoint starts the fallback at once instead of after the prompt timeouts;
1. one *object prompt* per object and view (4 requests): the AKAZE candidates in,
   ``<obj>_feature_points`` (<= 8) and ``<obj>_core_points`` (4) out;
2. one *relation prompt*: per view the numbered points to choose from and the task's
   description of the two points to track; the chosen peg and hole point per view
   and one relation per selector phase out.

Replies are read by :mod:`qpservo.selectors.reply` (reasoning dropped; JSON, Python
literals or the paper's format; structured output where the server has it) and
checked by :mod:`qpservo.selectors.validate` (the geometric reasoner). A refused reply
is sent back with the reason, up to ``retries`` times; transport failures are retried
likewise. A prompt that still fails falls back *on its own*: that part comes from the
geometric selector, the rest stays the model's (``selector.all_or_nothing`` makes any
failure a fallback of the whole selection; ``selector.fallback: fail`` raises). When
the endpoint itself fails (unreachable, timing out, bodies that are not chat
completions) the prompts not yet asked are not asked. The Selection names what came
from where (``sources``) and why (``fallback``).
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpservo.perception.observe import Observation, observe
from qpservo.selectors.base import (
    OBJECTS,
    VIEWS,
    ChosenPoint,
    ObjectSelection,
    Selection,
    SelectionError,
    selector_phases,
)
from qpservo.selectors.chat import ChatClient, ChatError, OpenAIChat, RecordingChat, Transcript
from qpservo.selectors.geometric import GeometricSelector, select_object, template_relations
from qpservo.selectors.policy import EndpointDown, FallbackPolicy, LLMFailure
from qpservo.selectors.prompting import (
    PROMPTS_DIR,
    load_prompt,
    object_message,
    relation_listing,
    relation_message,
)
from qpservo.selectors.reply import (
    ReplyError,
    one_line,
    parse_object_reply,
    parse_relation_reply,
    strip_reasoning,
)
from qpservo.selectors.schema import object_schema, relation_schema, response_format
from qpservo.selectors.validate import (
    check_relation,
    snap_to_candidates,
    validate_chosen,
    validate_object,
)

log = logging.getLogger("qpservo.selectors")

MAX_RATE_LIMIT_WAIT_S = 10.0
PROGRESS_EVERY_S = 1.0

__all__ = [
    "PROMPTS_DIR",
    "EndpointDown",
    "LLMFailure",
    "LLMSelector",
    "check_relation",
    "load_prompt",
    "snap_to_candidates",
    "validate_chosen",
    "validate_object",
]


class LLMSelector:
    """OpenAI-compatible chat selector; ``chat`` defaults to :class:`OpenAIChat` built
    from the task's selector settings (or the environment). ``progress(line)`` is
    called while a reply is awaited (about once a second)."""

    name = "llm"

    def __init__(
        self,
        chat: ChatClient | None = None,
        *,
        sleep: Callable[[float], None] = time.sleep,
        name: str | None = None,
        progress: Callable[[str], None] | None = None,
    ):
        self._chat = chat
        self._sleep = sleep
        self._progress = progress
        if name:
            self.name = name
        self.transcript: Transcript | None = None

    # -- public
    def select(
        self,
        task: Any,
        images: Mapping[str, np.ndarray] | None,
        *,
        seed: int = 0,
        observation: Observation | None = None,
    ) -> Selection:
        st = task.selector
        obs = observation if observation is not None else observe(task, images)
        if st.images and images is None:
            raise SelectionError("selector.images is on: the llm selector needs the images")
        notes: list[str] = []
        rec: RecordingChat | None = None
        try:
            chat = self._chat if self._chat is not None else self._client(st)
            rec = RecordingChat(chat, Transcript(meta={"task": task.name, "backend": self.name}))
            self.transcript = rec.transcript
            return self._run(task, obs, images if st.images else None, rec, seed, notes)
        except (LLMFailure, ChatError) as exc:
            reason = one_line(str(exc))
            msg = f"{self.name} selector failed: {reason}"
            log.warning(msg)
            notes.append(msg)
            if st.fallback == "fail":
                raise LLMFailure(msg + " (selector.fallback is 'fail')") from exc
            fb = f"falling back to the geometric selector (selector.fallback: {st.fallback})"
            log.warning(fb)
            notes.append(fb)
            return GeometricSelector().select(
                task,
                None,
                observation=obs,
                notes=tuple(notes),
                requested=self.name,
                fallback=(reason,),
            )
        finally:
            if st.record and rec is not None:
                rec.transcript.save(st.record)

    # -- internals
    @staticmethod
    def _client(st: Any) -> OpenAIChat:
        return OpenAIChat(
            base_url=st.base_url,
            model=st.model,
            api_key=st.api_key,
            timeout_s=st.timeout_s,
            temperature=st.temperature,
            max_tokens=st.max_tokens,
            structured=st.structured,
        )

    def _say(self, line: str) -> None:
        log.info(line)
        if self._progress is not None:
            self._progress(line)

    @contextmanager
    def _waiting(self, what: str, attempt: str) -> Iterator[None]:
        """Progress lines while a reply to ``what`` is awaited."""
        t0 = time.perf_counter()
        self._say(f"llm selector: asking for {what} ({attempt})")
        progress = self._progress
        if progress is None:
            yield
            return
        stop = threading.Event()

        def tick() -> None:
            while not stop.wait(PROGRESS_EVERY_S):
                dt = time.perf_counter() - t0
                progress(f"llm selector: waiting for {what} ({attempt}, {dt:.0f} s)")

        th = threading.Thread(target=tick, daemon=True)
        th.start()
        try:
            yield
        finally:
            stop.set()
            th.join()

    def _ask(
        self,
        chat: ChatClient,
        messages: list[dict[str, Any]],
        parse: Callable[[str], Any],
        *,
        retries: int,
        seed: int,
        what: str,
        notes: list[str],
        schema: dict | None = None,
    ) -> Any:
        errors = []
        transport = False
        for attempt in range(retries + 1):
            try:
                with self._waiting(what, f"attempt {attempt + 1}/{retries + 1}"):
                    reply = chat.complete(messages, seed=seed + attempt, schema=schema)
            except ChatError as exc:
                if exc.kind in ("config", "replay"):
                    raise
                transport = exc.transport
                errors.append(f"attempt {attempt + 1}: {exc}")
                log.warning("%s: %s", what, exc)
                notes.append(f"{what}: {exc}")
                if exc.kind == "rate_limit" and attempt < retries:
                    self._sleep(min(exc.retry_after_s or 1.0, MAX_RATE_LIMIT_WAIT_S))
                continue
            transport = False
            try:
                return parse(reply)
            except ReplyError as exc:
                errors.append(f"attempt {attempt + 1}: {exc}")
                log.warning("%s: bad reply: %s", what, exc)
                notes.append(f"{what}: reply rejected: {exc}")
                try:
                    answer = strip_reasoning(reply)
                except ReplyError:
                    answer = reply
                messages = [
                    *messages,
                    {"role": "assistant", "content": answer[:4000]},
                    {
                        "role": "user",
                        "content": f"Your answer was rejected: {exc}\nAnswer again, in exactly "
                        "the requested format, using only the listed points.",
                    },
                ]
        kind = EndpointDown if transport else LLMFailure
        last = errors[-1].split(": ", 1)[1]  # every attempt is in the notes
        raise kind(f"{what}: no valid answer after {retries + 1} attempts; last: {last}")

    def _check(self, chat: Any, st: Any) -> None:
        """The endpoint's health check (clients without one, e.g. replay, skip it)."""
        check = getattr(chat, "check", None)
        if check is None:
            return
        self._say(f"llm selector: checking the endpoint (within {st.health_timeout_s:g} s)")
        try:
            status = check(st.health_timeout_s)
        except ChatError as exc:
            raise EndpointDown(str(exc)) from None
        if status:
            self._say(f"llm selector: {status}")

    def _run(
        self,
        task: Any,
        obs: Observation,
        images: Any,
        chat: RecordingChat,
        seed: int,
        notes: list[str],
    ) -> Selection:
        st = task.selector
        self._check(chat, st)
        ctx = _Ctx(task, obs, images, chat, FallbackPolicy(self.name, st, notes), seed, notes)
        per = self._objects(ctx)
        chosen, rels = self._relations(ctx, per)
        per_obj = {
            o: {v: ObjectSelection(per[o][v][0], per[o][v][1], chosen[o][v]) for v in VIEWS}
            for o in OBJECTS
        }
        refused = getattr(chat.inner, "structured_refused", None)
        if refused:
            notes.append(f"structured output off: {refused}")
        return Selection(
            peg=per_obj["peg"],
            hole=per_obj["hole"],
            relations=rels,
            image_size=obs["left"].image_size,
            params=task.params,
            backend=ctx.policy.backend(),
            notes=tuple(notes),
            requested=self.name,
            fallback=tuple(ctx.policy.reasons),
            sources=ctx.policy.sources,
        )

    def _ask_in(self, ctx: _Ctx, msg: dict, parse: Callable[[str], Any], what: str, fmt: dict):
        st = ctx.task.selector
        return self._ask(
            ctx.chat,
            [msg],
            parse,
            retries=st.retries,
            seed=ctx.seed,
            what=what,
            notes=ctx.notes,
            schema=fmt,
        )

    def _objects(self, ctx: _Ctx) -> dict[str, dict[str, tuple[dict, dict]]]:
        """{obj: {view: (features, core)}}: the object prompts, each falling back alone."""
        st, obs, vision = ctx.task.selector, ctx.obs, ctx.images is not None
        per: dict[str, dict[str, tuple[dict, dict]]] = {o: {} for o in OBJECTS}
        for obj in OBJECTS:
            for view in VIEWS:
                what = f"{obj} points ({view} view)"
                vo = obs[view]

                def parse(reply: str, vo=vo, obj=obj):
                    f, c = parse_object_reply(reply, obj, numbered=vision)
                    return validate_object(vo, obj, f, c, snap_px=st.snap_px, numbered=vision)

                msg = object_message(
                    ctx.task, obs, obj, view, images=ctx.images, max_px=st.image_max_px
                )
                fmt = response_format(f"{obj}_points", object_schema(obj, numbered=vision))
                got = ctx.policy.attempt(
                    f"{obj}/{view}",
                    what,
                    functools.partial(self._ask_in, ctx, msg, parse, what, fmt),
                )
                if got is None:
                    g = select_object(vo, obj)
                    got = (dict(g.features), dict(g.core))
                per[obj][view] = got
        return per

    def _relations(self, ctx: _Ctx, per: dict) -> tuple[dict, dict[str, str]]:
        """({obj: {view: ChosenPoint}}, {phase: relation}) from the relation prompt."""
        task, obs, st = ctx.task, ctx.obs, ctx.task.selector
        phases = selector_phases(task)
        listing = relation_listing(obs, {o: {v: per[o][v][0] for v in VIEWS} for o in OBJECTS})
        listed = {v: [(r.obj, r.uv) for r in listing[v]] for v in VIEWS}

        def parse_rel(reply: str):
            r = parse_relation_reply(reply, VIEWS, numbered=True)
            chosen: dict[str, dict[str, ChosenPoint]] = {o: {} for o in OBJECTS}
            for obj in OBJECTS:
                for view in VIEWS:
                    if view not in r[obj]:
                        raise ReplyError(
                            f"give {obj}_feature_{view}: both views are needed (one point per "
                            "object and view)"
                        )
                    name, p = r[obj][view]
                    chosen[obj][view] = validate_chosen(
                        obs[view], obj, name, p, snap_px=st.semantic_snap_px, listed=listed[view]
                    )
            rels = {}
            for ph in phases:
                text = r["relations"].get(ph.name, r["relations"].get(ph.kind))
                if text is None:
                    raise ReplyError(
                        f"relations: give a relation for phase {ph.name!r} "
                        f"(keys: {[p.name for p in phases]})"
                    )
                check_relation(text, ph, obs, task.params)
                rels[ph.name] = text
            return chosen, rels

        msg = relation_message(
            task, obs, listing, phases, images=ctx.images, max_px=st.image_max_px
        )
        fmt = response_format("relations", relation_schema([p.name for p in phases]))
        got = ctx.policy.attempt(
            "relations", "relations", lambda: self._ask_in(ctx, msg, parse_rel, "relations", fmt)
        )
        if got is None:
            chosen = {o: {v: select_object(obs[v], o).chosen for v in VIEWS} for o in OBJECTS}
            got = (chosen, template_relations(task))
        return got


@dataclass(frozen=True)
class _Ctx:
    """One selection's inputs, passed between the steps."""

    task: Any
    obs: Observation
    images: Any
    chat: RecordingChat
    policy: FallbackPolicy
    seed: int
    notes: list[str]
