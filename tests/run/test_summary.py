"""The end-of-run table names the selector used and any fallback; no video, no gif."""

from qpservo.run.summary import print_summary


def report(**kw):
    base = {"success": True, "status": "ok", "stop_reason": "episode complete", "phases": []}
    return {**base, **kw}


def test_fallback_is_named_in_the_summary(tmp_path, capsys):
    (tmp_path / "episode.gif").write_bytes(b"x")  # left over from an earlier run
    r = report(
        selector_used="geometric",
        selector_requested="llm",
        selector_fallback=["health check: cannot reach http://127.0.0.1:9/v1/models: refused"],
    )
    print_summary(r, tmp_path, video=False)
    out = capsys.readouterr().out
    assert "SUCCESS (selector fell back)" in out
    assert "geometric (fallback from llm)" in out
    assert "selector fallback: health check: cannot reach" in out
    assert "episode.gif" not in out and "video" not in out


def test_partial_fallback_and_plain_runs(tmp_path, capsys):
    r = report(selector={"backend": "llm+geometric", "requested": "llm", "fallback": ["peg: x"]})
    print_summary(r, tmp_path)
    out = capsys.readouterr().out
    assert "llm+geometric (partial fallback)" in out and "selector fallback: peg: x" in out
    (tmp_path / "episode.gif").write_bytes(b"x")
    print_summary(report(selector={"backend": "geometric"}), tmp_path, video=True)
    out = capsys.readouterr().out
    assert "fell back" not in out and "episode.gif" in out


def test_settled_sse_alignment_end_error_and_descent_force_are_printed(tmp_path, capsys):
    r = report(
        sse_px={"left": 0.04, "right": 0.12},
        true_sse_px={"left": 0.16, "right": 0.27},
        alignment_end_error_px={"left": 0.03, "right": 0.11},
        true_alignment_end_error_px={"left": 0.15, "right": 0.26},
        max_descent_force_N=12.34,
    )
    print_summary(r, tmp_path, video=False)
    out = capsys.readouterr().out
    assert "settled SSE L / R [px]" in out and "0.04 / 0.12" in out
    assert "0.03 / 0.11 (0.15 / 0.26)" in out
    assert "max descent force [N]" in out and "12.3" in out
