"""Reply styles of real models, bad HTTP bodies, vision, health check and the
per-prompt fallback policy, against the loopback server on rendered images."""

import json
import re
import time

import numpy as np
import pytest
from fake_models import STYLES, StyleModel, decode_images, text_of
from fake_openai import FakeOpenAI, Scripted

from qpservo.perception.observe import observe
from qpservo.selectors import LLMSelector, ReplaySelector
from qpservo.selectors.chat import ChatError, read_completion
from qpservo.task.spec import Task
from qpservo.testing.synth import LEFT, RIGHT, Scene, render


@pytest.fixture(scope="module")
def scene():
    task = Task.from_yaml("tasks/cylinder.yaml")
    images = {"left": render(Scene(), LEFT)[0], "right": render(Scene(), RIGHT)[0]}
    return task, images, observe(task, images)


def with_llm(task, url, **kw):
    sel = {"backend": "llm", "base_url": url, "model": "fake", "retries": 1, **kw}
    return task.model_copy(update={"selector": task.selector.model_copy(update=sel)})


def assert_semantic(sel, obs):
    for v in ("left", "right"):
        assert np.allclose(sel.point("peg", v), obs[v].semantic["peg"]["peg_bottom_center"])
        assert np.allclose(sel.point("hole", v), obs[v].semantic["hole"]["hole_top_center"])


@pytest.mark.parametrize("style", STYLES)
def test_every_reply_style_is_accepted_as_the_model_chose(scene, style):
    task, images, obs = scene
    model = StyleModel(style, obs, max_px=320)
    kw = dict(images=True, image_max_px=320) if style == "vision" else {}
    with FakeOpenAI(model) as srv:
        sel = LLMSelector().select(with_llm(task, srv.base_url, **kw), images)
    assert sel.backend == "llm" and not sel.fallback, sel.notes
    assert not sel.notes, sel.notes  # first time right: no retry, no refusal
    assert len(srv.requests) == 5
    assert_semantic(sel, obs)
    assert sel.peg["left"].chosen.label == "bottom_center"
    assert sel.relations["approach"] == "|u_peg - u_hole| < lateral and v_peg < v_hole - delta"
    assert len(sel.hole["right"].features) == 6 and len(sel.hole["right"].core) == 4
    cands = {tuple(c) for c in obs["right"].candidates["hole"]}
    assert all(tuple(p) in cands for p in sel.hole["right"].features.values())
    # structured output is asked for by default; the schema is strict-mode shaped
    rf = srv.requests[0]["response_format"]
    assert rf["type"] == "json_schema" and rf["json_schema"]["strict"] is True
    if style == "vision":  # 4 object prompts with 1 view each, 1 relation prompt with 2
        assert len(model.images_seen) == 6
        assert all(max(wh) == 320 for wh in model.images_seen)


@pytest.mark.parametrize("crop", [True, False])
def test_vision_images_show_the_numbered_points(scene, crop):
    from qpservo.selectors.vision import view_window

    task, images, obs = scene
    with FakeOpenAI(StyleModel("vision", obs)) as srv:
        LLMSelector().select(with_llm(task, srv.base_url, images=True, image_crop=crop), images)
    rel = srv.requests[4]["messages"][0]
    left, right = decode_images(rel)
    assert max(left.shape[:2]) == 512  # the default image_max_px
    if not crop:
        assert left.shape == (384, 512, 3)  # 640x480 downscaled
    # the picture is the view's window: the peg's bottom centre is marked where it maps
    listed = [
        (float(u), float(v))
        for u, v in re.findall(
            r"\(u=([0-9.]+), v=([0-9.]+)\)", text_of(rel).split("right view:")[0]
        )
    ]
    x0, y0, x1, y1, s = view_window(
        images["left"].shape, np.array(listed), max_side_px=512, crop=crop
    )
    view_bgr = images["left"][y0:y1, x0:x1][..., ::-1].astype(int)
    import cv2

    plain = cv2.resize(view_bgr.astype(np.uint8), left.shape[1::-1], interpolation=cv2.INTER_AREA)
    diff = np.abs(left.astype(int) - plain.astype(int)).sum(axis=2) > 60
    q = obs["left"].semantic["peg"]["peg_bottom_center"]
    x, y = int(round((q[0] - x0) * s)), int(round((q[1] - y0) * s))
    assert diff[y - 1 : y + 2, x - 1 : x + 2].all(), "no dot drawn at the peg's point"
    assert 0.002 < diff.mean() < 0.3


def test_structured_output_refused_falls_back_to_plain(scene):
    task, images, obs = scene
    plain = StyleModel("fenced_json", obs)

    def script(req, n):
        if "response_format" in req:
            return Scripted(status=400, body={"error": {"message": "response_format unsupported"}})
        return plain(req, n)

    with FakeOpenAI(script) as srv:
        sel = LLMSelector().select(with_llm(task, srv.base_url), images)
    assert sel.backend == "llm" and not sel.fallback
    assert "response_format" in srv.requests[0] and "response_format" not in srv.requests[1]
    assert all("response_format" not in r for r in srv.requests[2:])  # asked once only
    assert len(srv.requests) == 6
    assert any("structured output off" in n and "HTTP 400" in n for n in sel.notes)


def test_reasoning_only_reply_is_refused_clearly(scene):
    task, images, obs = scene
    good = StyleModel("paper", obs)

    def script(req, n):
        if n == 0:
            return "<think>\nI need to look at the candidates ... centroid = {'u': sum(x)}"
        return good(req, n)

    with FakeOpenAI(script) as srv:
        sel = LLMSelector().select(with_llm(task, srv.base_url), images)
    assert sel.backend == "llm"
    assert any("only reasoning" in n and "max_tokens" in n for n in sel.notes)
    assert not any("object at 0x" in n for n in sel.notes)


def test_refusal_texts_never_show_object_reprs(scene):
    task, images, obs = scene
    good = StyleModel("paper", obs)

    def script(req, n):
        if n == 0:  # code outside a think block: refused, with the expression shown
            return "peg_feature_points = {'a': sum(p for p in pts)}\npeg_core_points = {}"
        return good(req, n)

    with FakeOpenAI(script) as srv:
        sel = LLMSelector().select(with_llm(task, srv.base_url), images)
    note = next(n for n in sel.notes if "reply rejected" in n)
    assert "contains an expression (Call: `sum(p for p in pts)`)" in note
    assert "object at" not in note and "<ast." not in note


@pytest.mark.parametrize(
    "scripted, match",
    [
        (
            Scripted(raw=b"<html><body>502 Bad Gateway</body></html>", content_type="text/html"),
            "HTTP 200 from .* \\(text/html\\) is not JSON: '<html><body>502 Bad Gateway",
        ),
        (
            Scripted(raw=b'{"id": "x", "choices": [{"message": {"content": "peg_fe'),
            '\\(application/json\\) is not JSON: \'\\{"id": "x", "choices"',
        ),
        (
            Scripted(raw=b"peg_feature_points = {}", content_type="text/plain"),
            "\\(text/plain\\) is not JSON",
        ),
        (Scripted(body={"id": "x", "object": "chat.completion"}), "has no 'choices'"),
    ],
)
def test_bodies_that_are_not_completions_are_retried_then_fall_back(scene, scripted, match):
    task, images, obs = scene
    with FakeOpenAI(lambda req, n: scripted) as srv:
        sel = LLMSelector().select(with_llm(task, srv.base_url), images)
    assert sel.backend == "geometric" and sel.requested == "llm"
    assert len(srv.requests) == 2  # retried once, then the endpoint counts as failed
    assert sel.fallback and all("\n" not in r for r in sel.fallback)
    import re

    assert re.search(match, sel.fallback[0]), sel.fallback[0]
    assert sel.fallback[1:] and all("not asked" in r for r in sel.fallback[1:])
    assert_semantic(sel, obs)


def test_bad_body_then_good_reply_is_used(scene):
    task, images, obs = scene
    good = StyleModel("bare_json", obs)

    def script(req, n):
        return (
            Scripted(raw=b"<html>oops</html>", content_type="text/html") if n == 0 else good(req, n)
        )

    with FakeOpenAI(script) as srv:
        sel = LLMSelector().select(with_llm(task, srv.base_url), images)
    assert sel.backend == "llm" and not sel.fallback
    assert any("text/html" in n for n in sel.notes)


def test_read_completion_messages():
    ok = json.dumps({"choices": [{"message": {"content": "x = {}", "reasoning_content": "r"}}]})
    assert read_completion(200, "application/json", ok, "srv") == "x = {}"
    empty = json.dumps({"choices": [{"message": {"content": "", "reasoning_content": "long"}}]})
    with pytest.raises(ChatError, match="reasoning but no answer: raise selector.max_tokens"):
        read_completion(200, "application/json", empty, "srv")
    with pytest.raises(ChatError, match="carries an error: 'upstream timeout'"):
        read_completion(200, "application/json", '{"error": {"message": "upstream timeout"}}', "s")


def test_dead_endpoint_falls_back_within_10_s_by_default(scene):
    task, images, obs = scene
    never = Scripted(delay_s=30.0)  # accepts the connection, never answers
    with FakeOpenAI(lambda req, n: never, models=never) as srv:
        t0 = time.perf_counter()
        sel = LLMSelector().select(with_llm(task, srv.base_url), images)
        dt = time.perf_counter() - t0
    assert dt < 10.0, dt
    assert sel.backend == "geometric" and len(srv.requests) == 0
    assert "health check: no answer" in sel.fallback[0] and "within 5 s" in sel.fallback[0]


def test_wrong_api_key_falls_back_at_once(scene):
    task, images, obs = scene
    with FakeOpenAI(lambda r, n: "x", models=Scripted(status=401)) as srv:
        sel = LLMSelector().select(with_llm(task, srv.base_url), images)
    assert sel.backend == "geometric" and "refuses the API key" in sel.fallback[0]
    assert len(srv.requests) == 0


def test_a_failed_peg_prompt_keeps_the_other_answers(scene):
    task, images, obs = scene
    good = StyleModel("fenced_json", obs)

    def script(req, n):
        text = req["messages"][0]["content"]
        if "peg candidate points" in text and "this is the left camera" in text:
            return "I am not sure which points you mean."
        return good(req, n)

    with FakeOpenAI(script) as srv:
        sel = LLMSelector().select(with_llm(task, srv.base_url), images)
    assert sel.backend == "llm+geometric"
    assert sel.sources == {
        "peg/left": "geometric",
        "peg/right": "llm",
        "hole/left": "llm",
        "hole/right": "llm",
        "relations": "llm",
    }
    assert len(sel.fallback) == 1 and sel.fallback[0].startswith("peg points (left view)")
    assert_semantic(sel, obs)
    with FakeOpenAI(script) as srv:  # the task may ask for all or nothing
        sel = LLMSelector().select(with_llm(task, srv.base_url, all_or_nothing=True), images)
    assert sel.backend == "geometric" and len(srv.requests) == 2


def test_a_pick_far_from_the_semantic_point_is_refused_then_corrected(scene):
    task, images, obs = scene
    good = StyleModel("fenced_json", obs)
    rel = []

    def script(req, n):
        text = req["messages"][0]["content"]
        if "candidate points (AKAZE)" in text:
            return good(req, n)
        rel.append(req)
        reply = json.loads(good(req, n).split("```json\n")[1].split("\n```")[0])
        if len(rel) == 1:  # first answer: the peg's lowest outline point, not its centre
            low = obs["left"].semantic["peg"]["peg_lowest"]
            reply["peg_feature_left"] = {"lowest": [float(low[0]), float(low[1])]}
        return json.dumps(reply)

    with FakeOpenAI(script) as srv:
        sel = LLMSelector().select(with_llm(task, srv.base_url), images)
    assert sel.backend == "llm" and not sel.fallback and len(rel) == 2
    why = rel[1]["messages"][2]["content"]
    assert "px from the centre of the peg's bottom face" in why
    assert "it is the lowest point of the peg's bottom edge" in why
    q = obs["left"].semantic["peg"]["peg_bottom_center"]
    assert f"{q[0]:.1f}" not in why  # the refusal does not hand over the answer
    assert_semantic(sel, obs)


def test_progress_lines_while_waiting(scene):
    task, images, obs = scene
    good = StyleModel("paper", obs)
    lines = []

    def script(req, n):
        out = good(req, n)
        return Scripted(text=out, delay_s=1.3) if n == 0 else out

    with FakeOpenAI(script) as srv:
        LLMSelector(progress=lines.append).select(with_llm(task, srv.base_url), images)
    assert any(ln.startswith("llm selector: checking the endpoint") for ln in lines)
    assert any("waiting for peg points (left view) (attempt 1/2, 1 s)" in ln for ln in lines)


def test_vision_record_then_replay_is_identical(scene, tmp_path):
    task, images, obs = scene
    path = tmp_path / "t.json"
    with FakeOpenAI(StyleModel("vision", obs)) as srv:
        t = with_llm(task, srv.base_url, images=True, record=str(path))
        live = LLMSelector().select(t, images)
    data = json.loads(path.read_text())
    urls = [
        p["image_url"]["url"]
        for ex in data["exchanges"]
        for p in ex["request"]["messages"][0]["content"]
        if p["type"] == "image_url"
    ]
    assert len(urls) == 6 and all(u.startswith("sha256:") for u in urls)
    assert path.stat().st_size < 60_000  # digests, not the pictures
    rep = ReplaySelector(path, strict=True).select(with_llm(task, "x", images=True), images)
    a, b = live.to_dict(), rep.to_dict()
    for k in ("peg", "hole", "relations"):
        assert json.dumps(a[k]) == json.dumps(b[k])
