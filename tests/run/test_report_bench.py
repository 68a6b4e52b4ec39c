"""Report writing, bench aggregation and the relation-region polygon."""

import json

import numpy as np
import pytest

from qpservo.run.bench import aggregate, episode_seed, markdown_tables, plan_jobs
from qpservo.run.plots import feasible_polygon, plot_error, plot_snapshots, write_animation
from qpservo.run.report import ReportWriter, percentiles_ms, write_json_atomic


def test_report_survives_crash(tmp_path):
    rw = ReportWriter(tmp_path, seed=3)
    rw.update(sim_time_s=1.5, sse_px={"left": np.float64(0.2), "right": float("nan")})
    rw.flush()
    with pytest.raises(RuntimeError):
        try:
            raise RuntimeError("boom")
        except RuntimeError as exc:
            rw.finish("crashed", f"{type(exc).__name__}: {exc}")
            raise
    data = json.loads((tmp_path / "report.json").read_text())
    assert data["status"] == "crashed" and data["stop_reason"] == "RuntimeError: boom"
    assert data["seed"] == 3 and data["sim_time_s"] == 1.5
    assert data["sse_px"] == {"left": 0.2, "right": None}
    assert "success" in data and data["success"] is None


def test_atomic_write_leaves_no_temp(tmp_path):
    write_json_atomic(tmp_path / "a.json", {"x": np.arange(3)})
    assert json.loads((tmp_path / "a.json").read_text()) == {"x": [0, 1, 2]}
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]


def test_percentiles_ms():
    p = percentiles_ms([0.001] * 99 + [0.1])
    assert p["median"] == pytest.approx(1.0)
    assert 1.0 < p["p99"] <= 100.0
    assert percentiles_ms([]) == {"median": None, "p99": None}


def test_plan_and_aggregate():
    jobs = plan_jobs([("cylinder", "tasks/cylinder.yaml")], trials=2, reps=3)
    assert len(jobs) == 2 * 3 * 2
    # adaptive and calibrated share the seed of a repetition, repetitions differ
    assert jobs[0].seed == jobs[1].seed == episode_seed("cylinder", 1, 0)
    assert len({j.seed for j in jobs}) == 6
    results = []
    for j in jobs:
        ok = not (j.controller == "adaptive" and j.rep == 0)
        results.append(
            (
                j,
                {
                    "success": ok,
                    "sse_px": {"left": 0.5, "right": 1.5},
                    "true_sse_px": {"left": 0.6, "right": None},
                    "align_error_mm": 1.0 + j.rep,
                    "max_descent_force_N": 2.0 * j.rep,
                    "collisions_before_insertion": int(j.rep == 2),
                    "phases": [
                        {"kind": "alignment", "reason": "settle timeout: not settled 3 s after"}
                        if j.rep == 1
                        else {"kind": "alignment", "reason": "settled: median error 0.1 px"}
                    ],
                },
            )
        )
    rows = aggregate(results)
    assert len(rows) == 4
    r = next(r for r in rows if r["trial"] == 1 and r["controller"] == "adaptive")
    assert r["reps"] == 3 and r["success_rate"] == pytest.approx(2 / 3)
    assert r["sse_px"] == {"left": 0.5, "right": 1.5}
    assert r["true_sse_px"]["right"] is None
    assert r["align_error_mm"] == pytest.approx(2.0) and r["align_error_mm_max"] == 3.0
    assert r["max_descent_force_N"] == 4.0 and r["collisions_before_insertion"] == 1
    assert r["settle_timeouts"] == 1
    md = markdown_tables(rows)
    assert "67% (100%)" in md and "0.50 / 0.60 (2.50)" in md  # settled SSE tracked / true
    assert "| 2.00 / 3.00 | 4.00 |" in md  # rim error mean / max, descent force


def test_feasible_polygon_half_plane_and_box():
    # |u_peg - u_hole| < 50 and v_peg < v_hole - 100 in the left view
    A = np.zeros((3, 8))
    A[0, [0, 2]] = [1, -1]
    A[1, [0, 2]] = [-1, 1]
    A[2, [1, 3]] = [1, -1]
    b = np.array([50.0, 50.0, -100.0])
    poly = feasible_polygon(A, b, ["left"] * 3, "left", np.array([320.0, 300.0]), (640, 480))
    assert poly[:, 0].min() == pytest.approx(270) and poly[:, 0].max() == pytest.approx(370)
    assert poly[:, 1].min() == pytest.approx(0) and poly[:, 1].max() == pytest.approx(200)
    empty = feasible_polygon(A, b, ["left"] * 3, "left", np.array([320.0, 50.0]), (640, 480))
    assert len(empty) == 0
    # rows of the other view do not restrict this one
    full = feasible_polygon(A, b, ["right"] * 3, "left", np.array([320.0, 50.0]), (640, 480))
    assert len(full) == 4


def test_pictures_are_written(tmp_path):
    t = np.linspace(0, 2, 50)
    err = {"left": np.exp(-t) * 100, "right": np.exp(-2 * t) * 80}
    phases = [
        {"name": "approach", "start_s": 0.0, "end_s": 1.0},
        {"name": "alignment", "start_s": 1.0, "end_s": 2.0},
    ]
    plot_error(tmp_path / "error.png", t, err, phases, true_err_px=err, title="test")
    img = np.zeros((48, 64, 3), np.uint8)
    frames = [("first", {"left": img, "right": img})]
    pts = [{"left": {"peg": np.array([10.0, 10.0])}, "right": {"hole": np.array([20.0, 30.0])}}]
    plot_snapshots(
        tmp_path / "snap.png", frames, pts, [{"left": np.array([[0, 0], [30, 0], [30, 20]])}]
    )
    write_animation(tmp_path / "ep.gif", [img, img + 100])
    for name in ("error.png", "snap.png"):
        assert (tmp_path / name).stat().st_size > 2000
    import imageio.v2 as imageio

    assert len(imageio.mimread(tmp_path / "ep.gif")) == 2


def test_tasks_outside_the_paper_get_no_paper_figures():
    jobs = plan_jobs([("cylinder_tight", "tasks/cylinder_tight.yaml")], trials=1, reps=1)
    rep = {"success": True, "sse_px": {"left": 0.1, "right": 0.2}, "true_sse_px": None}
    md = markdown_tables(aggregate([(j, rep) for j in jobs]))
    assert "100% (–) | 100% (–)" in md and "0.10 / – (–)" in md
    assert "(90%)" not in md and "(2.50)" not in md


def test_error_plot_of_a_run_stopped_between_log_appends(tmp_path):
    """A signal between one tick's appends leaves ``t`` one sample longer than the errors
    (seen in CI: SIGTERM mid-tick, "x and y must have same first dimension, (11,) and
    (10,)", the run exiting 2 instead of 143): the plot takes the common samples."""
    t = np.linspace(0, 1, 11)
    err = {"left": np.full(10, 5.0), "right": np.full(10, 4.0)}
    true_err = {"left": np.full(10, 5.5), "right": np.full(11, 4.5)}
    plot_error(tmp_path / "error.png", t, err, [], true_err_px=true_err)
    assert (tmp_path / "error.png").stat().st_size > 0
