"""The reply parser: dict literals only, tolerant of model habits, never evaluates."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import relations
from qpservo.selectors.llm import snap_to_candidates
from qpservo.selectors.reply import (
    ReplyError,
    parse_assignments,
    parse_object_reply,
    parse_relation_reply,
)

FIX = Path(__file__).parent / "fixtures"


def appendix_candidates() -> np.ndarray:
    text = (FIX / "appendix_candidates.txt").read_text()
    nums = [float(x) for x in __import__("re").findall(r"[uv]=([0-9.]+)", text)]
    return np.array(nums).reshape(-1, 2)


def test_appendix_object_reply_parses_to_the_papers_points():
    feats, core = parse_object_reply((FIX / "appendix_object_reply.txt").read_text(), "hole")
    assert feats == {
        "top_left": (303.0, 160.0),
        "top_right": (380.0, 161.0),
        "bottom_left": (291.0, 250.0),
        "bottom_right": (409.0, 252.0),
        "left_mid": (307.0, 197.0),
        "right_mid": (385.0, 179.0),
        "center_top": (357.0, 152.0),
        "center_bottom": (361.0, 285.0),
    }
    # the core dict is split across two code blocks in the paper
    assert core == {
        "top_center": (357.0, 152.0),
        "bottom_center": (361.0, 285.0),
        "left_center": (303.0, 226.0),
        "right_center": (394.0, 237.0),
    }


def test_appendix_candidates_and_validation_against_them():
    cands = appendix_candidates()
    assert len(cands) == 28 and tuple(cands[0]) == (363.0, 128.0)
    feats, core = parse_object_reply((FIX / "appendix_object_reply.txt").read_text(), "hole")
    # every feature point of the paper's reply is one of its candidates
    assert snap_to_candidates(feats, cands, 4.0, "hole") == feats
    # its core point (303, 226) is 1 px from candidate (302, 226): snapped ...
    snapped = snap_to_candidates({"left_center": core["left_center"]}, cands, 4.0, "hole")
    assert snapped == {"left_center": (302.0, 226.0)}
    # ... and (394, 237) is no candidate at all (nearest 11 px away): rejected
    with pytest.raises(ReplyError, match="not one of the listed candidates"):
        snap_to_candidates({"right_center": core["right_center"]}, cands, 4.0, "hole")


def test_appendix_relation_reply_strings_span_lines():
    r = parse_relation_reply((FIX / "appendix_relation_reply.txt").read_text())
    assert r["peg"] == {"left": ("bottom_center", (598.0, 449.0))}
    assert r["hole"] == {"left": ("top_center", (226.0, 398.0))}
    assert r["relations"] == {
        "approach": "|u_peg - u_hole| < 50 and v_peg > v_hole + 100",
        "alignment": "u_peg = u_hole and v_peg = v_hole + 30",
    }
    for text in r["relations"].values():
        relations.compile(text)  # both go through the DSL


def test_model_habits_are_accepted():
    text = """Sure! Here you go:
```python
peg_feature_points = {
    bottom_left: (u=301.5, v=200),   # a comment
    "bottom_right": [340, 201.25],
    “lowest”: (320, 210), ...}
peg_core_points = {'a': (1, 2), 'b': (3, 4), 'c': (5, 6), 'd': (7, 8),}
```
"""
    feats, core = parse_object_reply(text, "peg")
    assert feats == {
        "bottom_left": (301.5, 200.0),
        "bottom_right": (340.0, 201.25),
        "lowest": (320.0, 210.0),
    }
    assert len(core) == 4


@pytest.mark.parametrize(
    "text, match",
    [
        ("I cannot help with that.", "no `name = {...}` dict"),
        ("peg_feature_points = {'a': (1, 2)", "not closed"),
        ("peg_feature_points = {'a': __import__('os').system('echo hi')}", "not a literal"),
        ("peg_feature_points = {'a': (1, 2)}", "must assign"),
        ("peg_feature_points = {'a': 'x'}\npeg_core_points = {}", "expected a point"),
        ("peg_feature_points = {'a': (1, float('nan'))}\npeg_core_points={}", "not a literal"),
        ("peg_feature_points = {'a': (1e999, 2)}\npeg_core_points={'b': (1, 2)}", "not finite"),
        ("peg_feature_points = {'a': (True, 2)}\npeg_core_points={'b': (1, 2)}", "two numbers"),
        ("peg_feature_points = {1: (1, 2)}\npeg_core_points={'b': (1, 2)}", "strings"),
    ],
)
def test_bad_object_replies_raise_reply_error(text, match):
    with pytest.raises(ReplyError, match=match):
        parse_object_reply(text, "peg")


def test_code_in_a_reply_is_never_executed(tmp_path):
    marker = tmp_path / "pwned"
    text = f"peg_feature_points = {{'a': open({str(marker)!r}, 'w')}}"
    with pytest.raises(ReplyError):
        parse_assignments(text)
    assert not marker.exists()


def test_relation_reply_needs_one_point_per_object_and_view():
    text = (
        "peg_feature_left = {'a': (1, 2), 'b': (3, 4)}\nrelations = {'approach': 'u_peg < u_hole'}"
    )
    with pytest.raises(ReplyError, match="exactly one point"):
        parse_relation_reply(text)
    with pytest.raises(ReplyError, match="relations"):
        parse_relation_reply("peg_feature_left = {'a': (1, 2)}")
    with pytest.raises(ReplyError, match="relation string"):
        parse_relation_reply("relations = {'approach': 5}")


def test_huge_replies_are_refused():
    with pytest.raises(ReplyError, match="longer"):
        parse_assignments("x = {" + "1" * 60_000 + "}")
    with pytest.raises(ReplyError):
        parse_assignments("x = " + "{'a': " * 5000 + "1" + "}" * 5000)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=400))
def test_fuzz_only_reply_errors(text):
    try:
        parse_assignments(text)
    except ReplyError:
        pass


@settings(max_examples=100, deadline=None)
@given(
    st.dictionaries(
        st.text(min_size=1, max_size=10),
        st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4)),
        min_size=1,
        max_size=8,
    )
)
def test_round_trip_of_printed_dicts(d):
    text = f"peg_feature_points = {d!r}\npeg_core_points = {d!r}"
    feats, core = parse_object_reply(text, "peg")
    assert feats == {k: (float(u), float(v)) for k, (u, v) in d.items()}


def test_a_curly_quote_inside_a_straight_quoted_name_is_kept():
    # found by the round-trip property test: curly quotes are delimiters only when the
    # reply does not parse as written
    text = "peg_feature_points = {'\u2018': (0.0, 0.0)}\npeg_core_points = {'\u2018': (1.0, 2.0)}"
    feats, core = parse_object_reply(text, "peg")
    assert feats == {"\u2018": (0.0, 0.0)} and core == {"\u2018": (1.0, 2.0)}
    curly = (
        "peg_feature_points = {\u2018a\u2019: (1, 2)}\npeg_core_points = {\u201cb\u201d: (3, 4)}"
    )
    feats, core = parse_object_reply(curly, "peg")
    assert feats == {"a": (1.0, 2.0)} and core == {"b": (3.0, 4.0)}


def test_reasoning_blocks_are_dropped_before_parsing():
    answer = "peg_feature_points = {'a': (1, 2)}\npeg_core_points = {'b': (3, 4)}"
    think = "<think>\ncentroid = {'u': sum(p[0] for p in pts)}\npeg_core_points = {}\n</think>\n"
    assert parse_object_reply(think + answer, "peg") == ({"a": (1.0, 2.0)}, {"b": (3.0, 4.0)})
    for tag in ("reasoning", "thinking", "THINK"):
        assert parse_object_reply(f"<{tag}>x = {{1: 2}}</{tag}>{answer}", "peg")[0] == {
            "a": (1.0, 2.0)
        }
    # a template that puts <think> into the prompt: only the closing tag arrives
    assert parse_object_reply("so the points are ... </think>" + answer, "peg")[1] == {
        "b": (3.0, 4.0)
    }
    with pytest.raises(ReplyError, match="only reasoning"):
        parse_assignments("<think>\nlet me see, peg_feature_points = {'a': (1, 2)}")
    with pytest.raises(ReplyError, match="no answer after its reasoning"):
        parse_assignments("<think>all of it</think>\n")


@pytest.mark.parametrize(
    "text",
    [
        '```json\n{"peg_feature_points": {"a": [1, 2]}, "peg_core_points": {"b": [3, 4]}}\n```',
        'Here: {"peg_feature_points": {"a": {"u": 1, "v": 2}}, "peg_core_points": {"b": [3, 4]}}',
        "{'peg_feature_points': {'a': (1, 2)}, 'peg_core_points': {'b': (3, 4)}}",
        '{"peg_feature_points": [{"name": "a", "u": 1, "v": 2}],'
        ' "peg_core_points": [{"name": "b", "u": 3, "v": 4}]}',
        '```json\n{"peg_feature_points": {"a": [1, 2]}}\n```\n```json\n'
        '{"peg_core_points": {"b": [3, 4]}}\n```',
    ],
)
def test_json_and_literal_dicts_are_accepted(text):
    assert parse_object_reply(text, "peg") == ({"a": (1.0, 2.0)}, {"b": (3.0, 4.0)})


def test_numbers_are_points_only_where_the_prompt_numbered_them():
    text = (
        '{"peg_feature_points": {"a": 3, "b": "#4"}, '
        '"peg_core_points": [{"name": "c", "number": 5}]}'
    )
    assert parse_object_reply(text, "peg", numbered=True) == ({"a": 3, "b": 4}, {"c": 5})
    with pytest.raises(ReplyError, match="expected a point"):
        parse_object_reply(text, "peg")
    with pytest.raises(ReplyError, match="no point #9"):
        snap_to_candidates({"a": 9}, np.zeros((3, 2)), 4.0, "peg", numbered=True)


def test_non_literal_errors_name_the_expression_not_a_repr():
    text = "peg_feature_points = {'a': (1, 2) + (3, 4)}\npeg_core_points = {'b': (1, 2)}"
    with pytest.raises(ReplyError) as e:
        parse_object_reply(text, "peg")
    msg = str(e.value)
    assert "BinOp: `(1, 2) + (3, 4)`" in msg and "object at" not in msg
