"""``qpservo bench <port task> --lighting ...``: the regime x chain table, its JSON and
figure; a regime the threshold cannot see through ends every episode in a safe stop."""

from __future__ import annotations

import json

import pytest

from qpservo.run.port_lighting_bench import (
    aggregate_lighting,
    chain_overrides,
    markdown_lighting_table,
    parse_chains,
    parse_lighting,
    plot_lighting_bench,
)
from qpservo.settings.lighting import LIGHTING_PRESETS


def _rep(ok: bool, lat: float, *, lost: int = 0, reason: str = "converged: settled") -> dict:
    return {
        "success": ok,
        "status": "ok" if ok else "failed",
        "stop_reason": reason,
        "final_pose_error": {"lateral_mm": lat, "depth_mm": 0.1, "yaw_deg": None},
        "convergence_time_s": 2.5 if ok else None,
        "perception": {"lost_or_rejected": lost},
        "ticks": 100,
    }


def test_parse_options():
    assert parse_lighting("all") == list(LIGHTING_PRESETS)
    assert parse_lighting("dark, occluder") == ["dark", "occluder"]
    assert parse_lighting(None) is None
    with pytest.raises(ValueError, match="disco"):
        parse_lighting("dark,disco")
    with pytest.raises(ValueError, match="unknown chain"):
        parse_chains("threshold+edges")
    assert dict(chain_overrides("unet+matched:image")) == {
        "perception.segmenter": "unet",
        "perception.features": "matched",
        "perception.match.on": "image",
    }


def test_aggregate_table_and_figure(tmp_path):
    res = [
        (
            "p",
            "dark",
            "threshold+mask",
            0,
            _rep(False, 9.0, lost=16, reason="port lost: safe stop"),
        ),
        (
            "p",
            "dark",
            "threshold+mask",
            1,
            _rep(False, 8.0, lost=16, reason="port lost: safe stop"),
        ),
        ("p", "nominal", "threshold+matched", 0, _rep(True, 0.1)),
        ("p", "nominal", "threshold+mask", 0, _rep(True, 0.2)),
        ("p", "nominal", "threshold+mask", 1, _rep(False, 0.7)),
    ]
    rows = aggregate_lighting(res)
    assert [(r["regime"], r["chain"]) for r in rows] == [
        ("nominal", "threshold+mask"),
        ("nominal", "threshold+matched"),
        ("dark", "threshold+mask"),
    ]
    nm, _, dk = rows
    assert nm["success_rate"] == 0.5 and nm["failed_seeds"] == [1]
    assert nm["lateral_mm"] == pytest.approx((0.45, 0.7))
    assert dk["safe_stops"] == 2 and dk["lost_or_rejected_frames"] == 32
    assert dk["convergence_time_s"] == (None, None)
    md = markdown_lighting_table(rows)
    assert "| dark | threshold+mask | 2 | 0% |" in md and "32 / 200" in md
    plot_lighting_bench(tmp_path / "b.png", rows, title="t")
    assert (tmp_path / "b.png").stat().st_size > 1000


def test_bench_cli_dark_threshold_ends_in_safe_stops(tmp_path):
    """Without the auto gain (``perception.exposure: fixed``) the threshold sees nothing
    in the dark: the episode is a safe stop with the reason, not a success."""
    import yaml

    from qpservo.cli.main import main

    data = yaml.safe_load(open("tasks/refuel_port.yaml"))
    data["perception"]["exposure"] = "fixed"
    task = tmp_path / "refuel_port.yaml"
    task.write_text(yaml.safe_dump(data))
    out = tmp_path / "bench"
    code = main(
        ["bench", str(task), "--lighting", "dark", "--chains", "threshold+mask",
         "--reps", "1", "--image-size", "160x120", "--out", str(out), "--workers", "1"]
    )  # fmt: skip
    assert code == 0
    (row,) = json.loads((out / "bench.json").read_text())
    assert (row["regime"], row["chain"], row["episodes"]) == ("dark", "threshold+mask", 1)
    assert row["success_rate"] == 0.0 and row["safe_stops"] == 1 and row["crashed"] == 0
    (ep,) = json.loads((out / "episodes.json").read_text())
    rep = ep["report"]
    assert rep["stop_reason"].startswith("port lost: safe stop after 16 frames")
    assert rep["lighting"]["preset"] == "dark"
    assert (out / "bench.png").is_file() and (out / "bench.md").is_file()
    ep_dir = next((out / "episodes").iterdir())
    assert (ep_dir / "frames.png").is_file()


def test_worst_ratio_takes_the_worst_bound():
    from qpservo.run.port_lighting_bench import worst_ratio

    row = {"lateral_mm": (0.1, 0.25), "depth_mm": (1.0, 3.0), "yaw_deg": (None, None)}
    assert worst_ratio(row, {"lateral_mm": 0.5, "depth_mm": 1.0, "yaw_deg": 0.5}) == 3.0


def test_strip_keeps_lost_frames_once_and_in_time_order(tmp_path):
    import numpy as np

    from qpservo.perception.port_chain import ChainFrame
    from qpservo.run.port_pictures import StripCollector, plot_frame_strip

    rgb = np.zeros((40, 60, 3), np.uint8)
    mask = np.zeros((40, 60), bool)
    mask[10:20, 10:30] = True
    strip = StripCollector(every=1, keep=8)
    for k in range(40):
        lost = k in (0, 17)
        f = ChainFrame("lost" if lost else "mask", None if lost else mask, None, region=mask)
        strip(k / 30, rgb, f, mask)
    panels = strip.panels(6)
    labels = [lab for lab, _ in panels]
    assert len(panels) <= 6 and len(set(labels)) == len(labels)
    assert sum("lost" in lab for lab in labels) == 2
    times = [float(lab.split()[2]) for lab in labels]
    assert times == sorted(times) and len(strip.frames) <= 8
    plot_frame_strip(tmp_path / "f.png", panels, title="t")
    assert (tmp_path / "f.png").stat().st_size > 1000


def test_unet_chains_without_a_port_model_are_a_clear_error(tmp_path, capsys):
    from qpservo.cli.main import main
    from qpservo.cli.port import default_chains

    if "unet+mask" in default_chains():
        pytest.skip("a port model is shipped")
    code = main(
        ["bench", "tasks/refuel_port.yaml", "--lighting", "dark", "--chains", "unet+matched",
         "--reps", "1", "--out", str(tmp_path)]
    )  # fmt: skip
    assert code == 2 and "unet_port.onnx" in capsys.readouterr().err


def test_first_seed_extends_a_bench_with_the_next_seeds(tmp_path):
    """--first-seed 8 with 3 episodes a cell: seeds 8, 9, 10 (a second run after 0..7)."""
    import argparse

    from qpservo.cli.port import _lighting_jobs

    args = argparse.Namespace(world="sim", image_size="320x240", first_seed=8)
    jobs = _lighting_jobs(args, ["tasks/refuel_port.yaml"], ["glare"], [("unet+matched", 3)],
                          tmp_path)  # fmt: skip
    assert [j["seed"] for j in jobs] == [8, 9, 10]
    assert [j["options"]["seed"] for j in jobs] == [8, 9, 10]
    assert jobs[0]["out"].endswith("refuel_port-glare-unet+matched-8")
