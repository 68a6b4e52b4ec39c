"""Wire a world backend into the episode loop: ``qpservo run`` and each bench episode.

The world is opened by name through the ``qpservo.worlds`` entry-point group (the
simulator registers ``sim``), so this module never imports sim. A world backend
provides the ``Robot`` / ``StereoCamera`` / ``Clock`` protocols plus its robot
description (``urdf_path``) and the approximate tracked-point offset
(``peg_point_offset_guess``); a simulated one also provides ground truth for scoring.

Initial camera guess (adaptive law): the experiment's "rough nominal camera" is the
true camera perturbed by ``guess_*`` (focal error, rotation, translation, random
directions drawn from the seed), the paper's protocol for an uncalibrated start. The
calibrated baseline is given the true matrices.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import numpy as np

from qpservo import __version__
from qpservo.control.servo import StereoServo
from qpservo.model.camera import SIDES, PinholeCamera, perturbed
from qpservo.model.kinematics import RobotModel
from qpservo.run.episode import Episode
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


class _PegTracker:
    """The episode's view of ``perception.tracking.StereoTracker``: the peg point per view,
    None for a view where the track is lost this frame (the hole point is static)."""

    def __init__(self, task: Any, selection: Any, images: Any) -> None:
        from qpservo.perception.tracking import StereoTracker

        self.tracker = StereoTracker(task, selection, images)

    def update(self, images: Any) -> dict[str, np.ndarray | None]:
        states = self.tracker.update(images)
        return {
            s: None if states[s]["peg"].status == "lost" else states[s]["peg"].uv for s in SIDES
        }


def make_tracker(task: Any, selection: Any, images: Any) -> _PegTracker:
    return _PegTracker(task, selection, images)


def open_world(name: str, task: Task, **kw: Any) -> Any:
    """Open the world backend registered as ``qpservo.worlds:<name>``."""
    eps = {ep.name: ep for ep in entry_points(group="qpservo.worlds")}
    if name not in eps:
        raise ValueError(
            f"no world backend {name!r}; installed: {sorted(eps) or 'none'} "
            "(reinstall the package with `pip install -e .` to register the simulator)"
        )
    return eps[name].load()(task, **kw)


def camera_from_matrix(M: np.ndarray, width: int, height: int) -> PinholeCamera:
    """Decompose ``M = K [R | t]`` (3, 4) by RQ into a :class:`PinholeCamera`."""
    from scipy.linalg import rq

    K, R = rq(M[:, :3])
    S = np.diag(np.sign(np.diag(K)))  # positive focal lengths
    K, R = K @ S, S @ R
    t = np.linalg.solve(K, M[:, 3])
    if np.linalg.det(R) < 0:
        R, t = -R, -t
    scale = K[2, 2]
    return PinholeCamera(K / scale, R, t, width, height)


def initial_guess(world: Any, options: EpisodeOptions) -> dict[str, np.ndarray]:
    """The adaptive law's starting matrices: each true camera perturbed (seeded)."""
    w, h = world.image_size
    guess = {}
    for k, side in enumerate(SIDES):
        cam = camera_from_matrix(world.true_projection(side), w, h)
        rough = perturbed(
            cam,
            seed=options.seed * 2 + k,
            focal_error=options.guess_focal_error,
            rotation_deg=options.guess_rotation_deg,
            translation_m=options.guess_translation_m,
        )
        guess[side] = rough.M
    return guess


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


def run_episode_file(
    task_path: str | Path | Task,
    *,
    out_dir: str | Path | None,
    options: EpisodeOptions = EpisodeOptions(),
) -> dict:
    """Run one episode of the task (file or ``Task``) and return its report (also written
    to ``out_dir/report.json`` with the pictures, when ``out_dir`` is given)."""
    report = ReportWriter(
        out_dir,
        version=__version__,
        seed=options.seed,
        task=task_path.name if isinstance(task_path, Task) else str(task_path),
        controller=options.controller,
        trial=options.trial,
    )
    try:
        task = _task_for(task_path, options)
    except Exception as exc:
        report.finish("failed", f"{type(exc).__name__}: {exc}")
        raise
    world = open_world(
        options.world, task, seed=options.seed, trial=options.trial, image_size=options.image_size
    )
    try:
        w, h = world.image_size
        settings = task.controller.model_copy(update={"image_size": (w, h)})
        model = RobotModel.from_urdf(world.urdf_path, point_offset=world.peg_point_offset_guess)
        true_M = {s: world.true_projection(s) for s in SIDES}
        M0 = true_M if options.controller == "calibrated" else initial_guess(world, options)
        servo = StereoServo(
            model,
            M0["left"],
            M0["right"],
            settings,
            M_true=true_M if options.controller == "calibrated" else None,
        )
        frames: list[np.ndarray] = []

        def frame_hook(t, images, y_peg, y_hole, goal) -> None:
            if (
                options.video
                and len(frames) < 600
                and int(round(t / world.control_period_s)) % 3 == 0
            ):
                frames.append(_annotated_pair(images, y_peg, y_hole, goal))

        ep = Episode(
            task,
            world,
            world,
            world,
            servo=servo,
            selector=_selector(task, out_dir, options),
            tracker_factory=make_tracker,
            scoring=world,
            report=report,
            seed=options.seed,
            max_time_s=options.max_time_s,
            progress=_progress_printer() if options.progress else None,
            frame_hook=frame_hook,
        )
        try:
            result = ep.run()
            if ep.selection is not None:  # which selector was used, and any fallback
                fields = selector_fields(ep.selection)
                report.update(**fields)
                report.flush()
                result.update(fields)
        finally:
            if options.progress:
                sys.stderr.write("\n")
            if out_dir is not None and options.plots and ep.log.t:
                _write_pictures(Path(out_dir), ep, frames)
        return result
    finally:
        world.close()


def _selector(task: Task, out_dir: str | Path | None, options: EpisodeOptions) -> Any:
    """The task's selector; with ``options.record`` its transcript goes to the run folder
    (the geometric backend answers through the LLM path, see selectors.offline_model)."""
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


def _selector_row(report: dict) -> tuple[str, list[str]]:
    """('llm' / 'geometric (fallback from llm)' ..., the fallback reasons)."""
    sel = report.get("selector") or {}
    used = report.get("selector_used") or sel.get("backend") or "?"
    asked = report.get("selector_requested") or sel.get("requested") or used
    why = list(report.get("selector_fallback") or sel.get("fallback") or [])
    if not why:
        return used, []
    if used == "geometric":
        return f"geometric (fallback from {asked})", why
    return f"{used} (partial fallback)", why


def _annotated_pair(images, y_peg, y_hole, goal) -> np.ndarray:
    import cv2

    out = []
    for s in SIDES:
        img = np.ascontiguousarray(images[s])
        for uv, color in (
            (y_peg[s], (0, 255, 0)),
            (y_hole[s], (255, 0, 0)),
            (goal.y_star[s], (255, 255, 0)),
        ):
            cv2.circle(img, (int(round(uv[0])), int(round(uv[1]))), 4, color, 1, cv2.LINE_AA)
        out.append(cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2)))
    return np.hstack(out)


def _write_pictures(out: Path, ep: Episode, frames: list[np.ndarray]) -> None:
    from qpservo.run.plots import feasible_polygon, plot_error, plot_snapshots, write_animation

    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(ep.log.t)
    err = {s: np.asarray(ep.log.err[s]) for s in SIDES}
    true_err = {s: np.asarray(ep.log.true_err[s]) for s in SIDES}
    plot_error(
        out / "error.png",
        t,
        err,
        ep.phases,
        true_err_px=true_err,
        title=f"{ep.task.name}: feature error per view",
    )
    if ep.first_images is not None and ep.last_images is not None and ep.machine is not None:
        size = ep.camera.image_size
        first_spec = ep.machine.phases[0]
        regions = [
            {
                s: feasible_polygon(
                    first_spec.A, first_spec.b, _row_views(first_spec.A), s, ep.y_hole[s], size
                )
                for s in SIDES
            },
            {},
        ]
        pts0 = {s: {"peg": ep.selection.point("peg", s), "hole": ep.y_hole[s]} for s in SIDES}
        pts1 = {s: {"peg": ep.last_y_peg[s], "hole": ep.y_hole[s]} for s in SIDES}
        plot_snapshots(
            out / "snapshots.png",
            [
                (f"first frame ({first_spec.name} region)", ep.first_images),
                ("last frame", ep.last_images),
            ],
            [pts0, pts1],
            regions,
        )
    if frames:
        write_animation(out / "episode.gif", frames, fps=10)


def _row_views(A: np.ndarray) -> list[str]:
    views = []
    for row in A:
        left, right = np.any(row[:4] != 0), np.any(row[4:] != 0)
        views.append("left" if left and not right else "right" if right and not left else "mixed")
    return views


def print_summary(report: dict, out_dir: str | Path, *, video: bool = True) -> None:
    """The end-of-run table (names the selector used and any fallback)."""
    from rich.console import Console
    from rich.table import Table

    def f(x: Any, nd: int = 2) -> str:
        return "–" if x is None else f"{x:.{nd}f}" if isinstance(x, float) else str(x)

    used, why = _selector_row(report)
    verdict = "SUCCESS" if report.get("success") else "FAILED"
    if why:
        verdict += " (selector fell back)"
    tab = Table(title=f"qpservo run — {verdict}")
    tab.add_column("figure")
    tab.add_column("value", justify="right")
    sse = report.get("sse_px") or {}
    tsse = report.get("true_sse_px") or {}
    rows = [
        ("status", f"{report.get('status')} ({report.get('stop_reason')})"),
        ("selector", used),
        (
            "phases",
            " → ".join(
                f"{p['name']} {p['end_s'] - p['start_s']:.1f}s"
                for p in report.get("phases") or []
                if p.get("end_s") is not None
            ),
        ),
        ("steady-state error L / R [px]", f"{f(sse.get('left'))} / {f(sse.get('right'))}"),
        ("true SSE L / R [px]", f"{f(tsse.get('left'))} / {f(tsse.get('right'))}"),
        ("alignment error at rim [mm]", f(report.get("align_error_mm"))),
        ("insertion depth [mm]", f(report.get("insertion_depth_mm"), 1)),
        ("max constraint violation [px]", f(report.get("max_constraint_violation_px"))),
        ("collisions before insertion", f(report.get("collisions_before_insertion"))),
        (
            "tick median / p99 [ms]",
            f"{f((report.get('tick_ms') or {}).get('median'), 3)} / "
            f"{f((report.get('tick_ms') or {}).get('p99'), 3)}",
        ),
        ("QP median [ms]", f((report.get("qp_ms") or {}).get("median"), 3)),
        ("render median [ms]", f(report.get("render_ms"), 1)),
        (
            "sim / wall time [s]",
            f"{f(report.get('sim_time_s'), 1)} / {f(report.get('wall_time_s'), 1)}",
        ),
    ]
    for k, v in rows:
        tab.add_row(k, v)
    Console().print(tab)
    for line in why[:3]:
        print(f"selector fallback: {line}")
    if len(why) > 3:
        print(f"selector fallback: ... and {len(why) - 3} more (report.json)")
    names = ["error.png", "snapshots.png"] + (["episode.gif"] if video else [])
    present = [n for n in names if (Path(out_dir) / n).exists()]
    print(f"report: {out_dir}/report.json" + "".join(f", {n}" for n in present))
