"""Wire a world backend into the episode loop: ``qpservo run`` and each bench episode.

The world is opened by name through the ``qpservo.worlds`` entry-point group (the
simulator registers ``sim``), so this module never imports sim. A world backend
provides the ``Robot`` / ``StereoCamera`` / ``Clock`` protocols plus its robot
description (``urdf_path``) and the approximate tracked-point offset
(``peg_point_offset_guess``); a simulated one also provides ground truth for scoring.

Initial camera guess (adaptive law): the world's ``initial_camera_guess`` (a simulated world
perturbs its true cameras by ``guess_*``: focal error, rotation, translation, random
directions drawn from the seed, the paper's protocol for an uncalibrated start). The
calibrated baseline is given the true matrices.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import numpy as np

from qpservo import __version__
from qpservo.control.servo import StereoServo
from qpservo.interfaces import CameraGuess, Scoring
from qpservo.model.camera import SIDES
from qpservo.model.kinematics import RobotModel
from qpservo.run.episode import Episode, LoopLimits
from qpservo.run.peg_tracker import EpisodeTracker
from qpservo.run.pictures import annotated_pair, write_pictures
from qpservo.run.report import ReportWriter
from qpservo.task.spec import Task


@dataclass(frozen=True)
class EpisodeOptions:
    seed: int = 0
    trial: int | None = 1  # 1-based; None: random configuration from the seed
    selector: str | None = None  # override of the task's selector backend
    transcript: str | None = None  # replay backend's transcript
    controller: str = "adaptive"  # adaptive | calibrated
    world: str = "sim"
    image_size: tuple[int, int] | None = None
    video: bool = True
    record: bool = False  # save the selector's transcript as out_dir/transcript.json
    progress: bool = True
    plots: bool = True
    guess_focal_error: float = 0.30
    guess_rotation_deg: float = 15.0
    guess_translation_m: float = 0.10
    max_time_s: float = 90.0
    viewer: str | None = None  # "rerun" (live) or "rerun:FILE.rrd" (qpservo.run.viewer)


def make_tracker(task: Any, selection: Any, images: Any) -> EpisodeTracker:
    """The loop's tracker: the peg every frame, the static hole on a schedule."""
    return EpisodeTracker(task, selection, images)


#: backends that live in qpservo itself, found even when the installed package metadata
#: predates their entry point (an editable install made before they were added)
_BUILTIN_WORLDS = {"ur_rtde": "qpservo.worlds.ur_rtde:open_world"}


def _world_entry(name: str) -> Callable[..., Any]:
    eps = {ep.name: ep for ep in entry_points(group="qpservo.worlds")}
    if name not in eps and name in _BUILTIN_WORLDS:
        import importlib

        module, attr = _BUILTIN_WORLDS[name].split(":")
        return getattr(importlib.import_module(module), attr)
    if name not in eps:
        raise ValueError(
            f"no world backend {name!r}; installed: {sorted(eps) or 'none'} "
            "(reinstall the package with `pip install -e .` to register the simulator)"
        )
    return eps[name].load()


def open_world(name: str, task: Task, **kw: Any) -> Any:
    """Open the world backend registered as ``qpservo.worlds:<name>``."""
    return _world_entry(name)(task, **kw)


def world_plan(name: str, task: Task, *, image_size: tuple[int, int] | None = None) -> str:
    """What a run in world ``name`` would command, connecting to nothing: the backend's
    ``open_world(..., dry_run=True).plan()`` (ValueError for a world without a dry run)."""
    import inspect

    fn = _world_entry(name)
    if "dry_run" not in inspect.signature(fn).parameters:
        raise ValueError(f"world {name!r} has no dry run (a simulated world: just run it)")
    world = fn(task, image_size=image_size, dry_run=True)
    try:
        return world.plan()
    finally:
        world.close()


def _servo(world: Any, model: RobotModel, settings: Any, options: EpisodeOptions) -> StereoServo:
    """The controller: the adaptive one starts from the world's rough camera guess, the
    calibrated baseline is given the true matrices (a simulated world's scoring only)."""
    if options.controller == "calibrated":
        if not isinstance(world, Scoring):
            raise ValueError("the calibrated baseline needs a simulated world's true cameras")
        true_M = {s: world.true_projection(s) for s in SIDES}
        return StereoServo(model, true_M["left"], true_M["right"], settings, M_true=true_M)
    guess = CameraGuess(
        focal_error=options.guess_focal_error,
        rotation_deg=options.guess_rotation_deg,
        translation_m=options.guess_translation_m,
    )
    M0 = world.initial_camera_guess(seed=options.seed, guess=guess)
    return StereoServo(model, M0["left"], M0["right"], settings)


def _task_for(path: str | Path | Task, options: EpisodeOptions) -> Task:
    task = path if isinstance(path, Task) else Task.from_yaml(path)
    sel: dict[str, Any] = {}
    if options.selector is not None:
        sel["backend"] = options.selector
    if options.transcript is not None:
        sel["transcript"] = options.transcript
    ctrl: dict[str, Any] = {"law": options.controller}
    if options.image_size is not None:
        ctrl["image_size"] = tuple(options.image_size)
    return task.model_copy(
        update={
            "selector": task.selector.model_copy(update=sel),
            "controller": task.controller.model_copy(update=ctrl),
        }
    )


def _progress_printer() -> Any:
    def show(line: str) -> None:
        sys.stderr.write("\r" + line + " " * 4)
        sys.stderr.flush()

    return show


def run_episode(
    task: str | Path | Task,
    *,
    out_dir: str | Path | None,
    options: EpisodeOptions = EpisodeOptions(),
    wrap: Callable[[Any], Any] | None = None,
    on_frame: Callable[..., None] | None = None,
) -> dict:
    """Run one episode of the task (file or ``Task``) and return its report (also written
    to ``out_dir/report.json`` with the pictures, when ``out_dir`` is given). ``wrap``:
    applied to the opened world before the loop sees it (e.g.
    :class:`qpservo.testing.faults.FaultyWorld` to inject faults). ``on_frame(t, images,
    y_peg, y_hole, goal)``: called after every control tick with the points the tick used
    (e.g. to compare them with the ground truth, ``benchmarks/true_sse_bench.py``)."""
    report = ReportWriter(
        out_dir,
        version=__version__,
        seed=options.seed,
        task=task.name if isinstance(task, Task) else str(task),
        controller=options.controller,
        trial=options.trial,
    )
    try:
        spec = _task_for(task, options)
    except Exception as exc:
        report.finish("failed", f"{type(exc).__name__}: {exc}")
        raise
    world = open_world(
        options.world, spec, seed=options.seed, trial=options.trial, image_size=options.image_size
    )
    try:
        w = world if wrap is None else wrap(world)
        return _run_in(
            w, spec, report, out_dir, options, on_frame=on_frame, every_frame=wrap is not None
        )
    finally:
        world.close()


#: the name of the first build, kept for existing scripts
run_episode_file = run_episode


def _run_in(
    world: Any,
    task: Task,
    report: ReportWriter,
    out_dir,
    options: EpisodeOptions,
    *,
    on_frame: Callable[..., None] | None = None,
    every_frame: bool = False,
) -> dict:
    """Build the controller and the loop in an open world, run, write the pictures.
    ``every_frame``: render every tick (a wrapped world's injected faults count frames)."""
    settings = _controller_settings(task, world)
    model = RobotModel.from_urdf(world.urdf_path, point_offset=world.peg_point_offset_guess)
    frames: list[np.ndarray] = []
    from qpservo.run.viewer import open_viewer

    viewer = open_viewer(options.viewer, name=f"{task.name}-seed{options.seed}")

    def frame_hook(t, images, y_peg, y_hole, goal) -> None:
        if on_frame is not None:
            on_frame(t, images, y_peg, y_hole, goal)
        every_third = int(round(t / world.control_period_s)) % 3 == 0
        if options.video and len(frames) < 600 and every_third:
            frames.append(annotated_pair(images, y_peg, y_hole, goal))
        if viewer is not None:
            viewer.on_frame(ep, t, images, y_peg, y_hole, goal)

    ep = Episode(
        task,
        world,
        world,
        world,
        servo=_servo(world, model, settings, options),
        selector=_selector(task, out_dir, options),
        tracker_factory=make_tracker,
        scoring=world if isinstance(world, Scoring) else None,  # a real cell has no truth
        report=report,
        seed=options.seed,
        limits=LoopLimits(max_time_s=options.max_time_s),
        progress=_progress_printer() if options.progress else None,
        # no hook when nothing reads the frames: the loop then skips the renders it need not
        frame_hook=frame_hook if on_frame or options.video or viewer else None,
        every_frame=every_frame,
        phase_hook=getattr(world, "phase_started", None),
    )
    try:
        result = ep.run()
        if ep.selection is not None:  # which selector was used, and any fallback
            fields = selector_fields(ep.selection)
            report.update(**fields)
            report.flush()
            result.update(fields)
    finally:
        _after_run(ep, viewer, frames, out_dir, options)
    return result


def _controller_settings(task: Task, world: Any):
    """The task's controller settings for this world: its image size, and the robot's
    speedj acceleration where the task leaves it unset."""
    settings = task.controller.model_copy(update={"image_size": tuple(world.image_size)})
    if settings.joint_acceleration_rad_s2 is None:
        a_max = task.scene.accel_limit_rad_s2
        settings = settings.model_copy(update={"joint_acceleration_rad_s2": a_max})
    return settings


def _after_run(ep, viewer, frames: list, out_dir, options: EpisodeOptions) -> None:
    """However the run ended: close the viewer, end the progress line, write the pictures
    of what was logged."""
    if viewer is not None:
        viewer.close()
    if options.progress:
        sys.stderr.write("\n")
    if out_dir is not None and options.plots and ep.log.t:
        write_pictures(Path(out_dir), ep, frames)


def _selector(task: Task, out_dir: str | Path | None, options: EpisodeOptions) -> Any:
    """The task's selector; with ``options.record`` its transcript goes to the run folder
    (the geometric backend answers through the LLM path, see selectors.recording)."""
    from qpservo.selectors import LLMSelector, make_selector
    from qpservo.selectors.recording import RecordedGeometricSelector

    progress = _progress_printer() if options.progress else None
    if not options.record:
        return make_selector(task, progress=progress)
    if out_dir is None:
        raise ValueError("recording a transcript needs an output folder (--out)")
    path = Path(out_dir) / "transcript.json"
    backend = task.selector.backend
    if backend == "geometric":
        return RecordedGeometricSelector(path)
    if backend == "llm":
        return _RecordingLLM(LLMSelector(progress=progress), path)
    raise ValueError(f"--record works with the geometric or llm selector, not {backend!r}")


class _RecordingLLM:
    def __init__(self, llm: Any, path: Path) -> None:
        self.llm, self.path, self.name = llm, path, llm.name

    def select(self, task: Task, images: Any, **kw: Any) -> Any:
        sel = task.selector.model_copy(update={"record": str(self.path)})
        return self.llm.select(task.model_copy(update={"selector": sel}), images, **kw)


def selector_fields(selection: Any) -> dict[str, Any]:
    """Top-level report fields: the selector used, the one asked for, why it fell back."""
    return {
        "selector_used": selection.backend,
        "selector_requested": selection.requested,
        "selector_fallback": list(selection.fallback),
    }
