"""Wire a world to the eye-in-hand episode: ``qpservo run`` / ``qpservo bench`` of an
eye-in-hand task (``mode: eye_in_hand``).

The world is opened by name through the ``qpservo.worlds`` entry points (the simulator
registers ``sim_port``) or as ``module:function``; until the package is reinstalled
(``pip install -e .`` registers the new entry point) the name ``sim_port`` falls back
to ``sim.port_world:open_port_world``.
"""

from __future__ import annotations

import importlib
import sys
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import numpy as np

from qpservo import __version__
from qpservo.control.eye_in_hand import ArmCamera, EyeInHandServo
from qpservo.perception.port_chain import ChainFrame, PortChain
from qpservo.run.eye_in_hand import UNITS, PortEpisode, port_report
from qpservo.run.port_pictures import StripCollector, draw_chain_frame, plot_frame_strip
from qpservo.task.eye_in_hand import EyeInHandTask

_FALLBACK = {"sim_port": "sim.port_world:open_port_world"}


@dataclass(frozen=True)
class PortEpisodeOptions:
    seed: int = 0
    world: str = "sim_port"
    image_size: tuple[int, int] | None = None
    video: bool = True
    plots: bool = True
    progress: bool = False
    overrides: tuple[tuple[str, Any], ...] = ()  # (dotted task key, value), e.g. lighting


def with_overrides(task: EyeInHandTask, overrides) -> EyeInHandTask:
    """The task with ``overrides`` ((dotted key, value) pairs, e.g.
    ``("scene.lighting", "dark")``, ``("perception.features", "matched")``) applied and
    validated again (a bad key or value is a TaskError naming it)."""
    if not overrides:
        return task
    data = task.model_dump()
    for key, value in overrides:
        node = data
        *parents, leaf = key.split(".")
        for k in parents:
            node = node.setdefault(k, {})
        node[leaf] = value
    return EyeInHandTask.from_dict(data, source=f"{task.name} with {dict(overrides)}")


def open_port_world(name: str, task: EyeInHandTask, **kw: Any) -> Any:
    eps = {ep.name: ep for ep in entry_points(group="qpservo.worlds")}
    if name in eps:
        return eps[name].load()(task, **kw)
    spec = name if ":" in name else _FALLBACK.get(name)
    if spec is None:
        raise ValueError(
            f"no world backend {name!r}; installed: {sorted(eps) or 'none'}; "
            "or pass module:function"
        )
    mod, fn = spec.split(":", 1)
    return getattr(importlib.import_module(mod), fn)(task, **kw)


def run_port_episode_file(
    task_path: str | Path | EyeInHandTask,
    *,
    out_dir: str | Path | None,
    options: PortEpisodeOptions = PortEpisodeOptions(),
) -> dict:
    """Run one eye-in-hand episode; returns the report (also ``out_dir/report.json`` with
    ``error.png``, ``snapshots.png`` and ``episode.gif``)."""
    task = task_path if isinstance(task_path, EyeInHandTask) else EyeInHandTask.from_yaml(task_path)
    task = with_overrides(task, options.overrides)
    report = port_report(
        out_dir,
        version=__version__,
        seed=options.seed,
        task=task.name,
        mode="eye_in_hand",
        keyed=task.port.keyed,
        chain=f"{task.perception.segmenter}+{task.perception.features}",
    )
    world = open_port_world(options.world, task, seed=options.seed, image_size=options.image_size)
    try:
        camera = ArmCamera.from_urdf(world.urdf_path, camera_frame=world.camera_frame)
        servo = EyeInHandServo(camera, world.intrinsics, world.image_size, task.controller)
        frames: list[np.ndarray] = []
        strip = StripCollector()
        lighting = getattr(world, "lighting", None)
        if lighting is not None and hasattr(lighting, "record"):
            report.update(lighting=lighting.record())

        def hook(t, rgb, frame: ChainFrame, desired) -> None:
            k = int(round(t / world.control_period_s))
            if options.plots:
                strip(t, rgb, frame, desired)
            if options.video and len(frames) < 400 and k % 3 == 0:
                frames.append(draw_chain_frame(rgb, frame, desired))

        ep = PortEpisode(
            task,
            world,
            world,
            world,
            servo=servo,
            chain=PortChain.from_task(task),
            scoring=world,
            report=report,
            frame_hook=hook,
        )
        try:
            result = ep.run()
        finally:
            if out_dir is not None and options.plots and ep.log.t:
                _pictures(Path(out_dir), ep, frames, strip)
        return result
    finally:
        world.close()


def _pictures(out: Path, ep: PortEpisode, frames: list[np.ndarray], strip: StripCollector):
    from qpservo.run.plots import plot_feature_errors, plot_region_snapshots, write_animation

    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(ep.log.t)
    errs = {k: np.asarray(v) for k, v in ep.log.errors.items()}
    if errs:  # none when the chain never saw the port
        plot_feature_errors(
            out / "error.png", t, errs, units=UNITS, title=f"{ep.task.name}: feature errors s - s*"
        )
    if ep.first is not None and ep.last is not None and ep.desired is not None:
        des = ep.desired[1]
        plot_region_snapshots(
            out / "snapshots.png",
            [
                ("desired view (taught)", ep.desired[0], des, des),
                ("first frame: region O over the desired one", ep.first[0], ep.first[1], des),
                ("last frame", ep.last[0], ep.last[1], des),
            ],
        )
    panels = strip.panels()
    if panels:
        p = ep.task.perception
        light = (ep.report.data.get("lighting") or {}).get("preset", "nominal")
        plot_frame_strip(
            out / "frames.png",
            panels,
            title=f"{ep.task.name}, {light} light, {p.segmenter}+{p.features}: mask (yellow), "
            "region O (cyan), matched contour (green), taught region (magenta)",
        )
    if frames:
        write_animation(out / "episode.gif", frames, fps=10)


def print_port_summary(report: dict, out_dir: str | Path) -> None:
    from rich.console import Console
    from rich.table import Table

    def f(x: Any, nd: int = 3) -> str:
        return "–" if x is None else f"{x:.{nd}f}" if isinstance(x, float) else str(x)

    fe = report.get("final_pose_error") or {}
    tab = Table(
        title=f"qpservo run (eye-in-hand) — {'SUCCESS' if report.get('success') else 'FAILED'}"
    )
    tab.add_column("figure")
    tab.add_column("value", justify="right")
    for k, v in (
        ("status", f"{report.get('status')} ({report.get('stop_reason')})"),
        ("observability", report.get("observability")),
        ("final lateral / depth [mm]", f"{f(fe.get('lateral_mm'))} / {f(fe.get('depth_mm'))}"),
        ("final yaw / tilt [deg]", f"{f(fe.get('yaw_deg'))} / {f(fe.get('tilt_deg'))}"),
        ("convergence time [s]", f(report.get("convergence_time_s"), 2)),
        ("max overshoot [%]", f(100 * max((report.get("overshoot") or {0: 0.0}).values()), 2)),
        ("tick median [ms]", f((report.get("tick_ms") or {}).get("median"), 2)),
        (
            "sim / wall time [s]",
            f"{f(report.get('sim_time_s'), 1)} / {f(report.get('wall_time_s'), 1)}",
        ),
    ):
        tab.add_row(k, str(v))
    Console().print(tab)
    print(
        f"report: {out_dir}/report.json, error.png, snapshots.png, frames.png, episode.gif",
        file=sys.stdout,
    )
