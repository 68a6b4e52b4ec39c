"""The peg-in-hole bench across lightings: derived task files through the real parser,
the job plan, the aggregation and table, the CLI's clear errors."""

from __future__ import annotations

import pytest

from qpservo.run.bench import episode_seed
from qpservo.run.bench_lighting import (
    aggregate_stereo_lighting,
    derived_task,
    markdown_stereo_lighting,
    parse_segmenters,
    plan_lighting_jobs,
)
from qpservo.task.spec import Task


def test_parse_segmenters():
    assert parse_segmenters("hsv, unet") == ["hsv", "unet"]
    with pytest.raises(ValueError, match="unknown segmenter"):
        parse_segmenters("hsv,otsu")


def test_derived_task_sets_lighting_and_segmenter(tmp_path):
    p = derived_task("tasks/cylinder.yaml", "dark", "unet", tmp_path)
    assert p == tmp_path / "tasks" / "cylinder-dark-unet.yaml"
    t = Task.from_yaml(p)
    base = Task.from_yaml("tasks/cylinder.yaml")
    assert t.scene.lighting.preset == "dark" and t.perception.segmenter == "unet"
    assert t.phases == base.phases and t.scene.trials == base.scene.trials


def test_plan_shares_the_seeds_across_regimes(tmp_path):
    jobs = plan_lighting_jobs(
        ["tasks/cylinder.yaml"], ["nominal", "dark"], ["hsv", "unet"], trials=1, reps=2,
        controllers=["adaptive"], selector="geometric", out_dir=str(tmp_path),
    )  # fmt: skip
    assert len(jobs) == 2 * 2 * 2
    assert {(j.regime, j.segmenter) for j in jobs} == {
        (g, s) for g in ("nominal", "dark") for s in ("hsv", "unet")
    }
    assert {j.seed for j in jobs} == {episode_seed("cylinder", 1, r) for r in (0, 1)}
    assert all(j.task_path.endswith(f"cylinder-{j.regime}-{j.segmenter}.yaml") for j in jobs)
    assert len({j.out_dir for j in jobs}) == len(jobs)


def test_aggregate_and_table(tmp_path):
    jobs = plan_lighting_jobs(
        ["tasks/cylinder.yaml"], ["nominal", "dark"], ["hsv"], trials=1, reps=2,
        controllers=["adaptive"], selector="geometric", out_dir=str(tmp_path),
    )  # fmt: skip
    reps = [
        {"success": True, "true_sse_px": {"left": 0.4, "right": 0.6}, "align_error_mm": 0.5,
         "status": "ok"},
        {"success": False, "true_sse_px": {"left": 1.0, "right": 0.2}, "align_error_mm": 2.5,
         "status": "ok"},
        {"success": False, "status": "failed", "stop_reason": "alignment: safe stop: lost"},
        {"success": False, "status": "crashed", "stop_reason": "RuntimeError: x"},
    ]  # fmt: skip
    rows = aggregate_stereo_lighting(list(zip(jobs, reps, strict=True)))
    nominal, dark = rows
    assert (nominal["regime"], dark["regime"]) == ("nominal", "dark")
    assert nominal["success_rate"] == 0.5 and nominal["episodes"] == 2
    assert nominal["true_sse_px_mean"] == pytest.approx(0.8)  # worst views 0.6 and 1.0
    assert nominal["true_sse_px_max"] == pytest.approx(1.0)
    assert nominal["align_error_mm_max"] == pytest.approx(2.5)
    assert dark["stopped"] == 1 and dark["crashed"] == 1 and dark["success_rate"] == 0.0
    md = markdown_stereo_lighting(rows)
    assert "| cylinder | dark | hsv | adaptive | 2 | 0% |" in md


def test_cli_errors(tmp_path, capsys):
    from qpservo.cli.main import main

    base = ["bench", "tasks/cylinder.yaml", "--out", str(tmp_path), "--workers", "1"]
    assert main([*base, "--chains", "unet+matched"]) == 2
    assert "--chains is for eye-in-hand tasks" in capsys.readouterr().err
    assert main([*base, "--lighting", "dusk"]) == 2
    assert "unknown preset" in capsys.readouterr().err
    assert main([*base, "--lighting", "dark", "--segmenters", "otsu"]) == 2
    assert "unknown segmenter" in capsys.readouterr().err
