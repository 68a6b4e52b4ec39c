"""The episode tracker on recorded frames: its time per frame, and whether two code versions
give the same numbers.

    # record the tracker's inputs of one bench episode (the selection's points and every
    # frame the loop hands the tracker; ~400 MB at 640x480)
    MUJOCO_GL=egl python benchmarks/tracker_replay.py record tasks/square.yaml --trial 1 \\
        --rec /tmp/square.pkl
    # replay them through qpservo.run.peg_tracker.EpisodeTracker (the loop's tracker):
    # CPU time per frame (best of --reps), every output written with --out
    python benchmarks/tracker_replay.py replay /tmp/square.pkl --reps 3 --out /tmp/a.pkl
    # ... on another checkout, then compare the outputs frame by frame, exactly
    python benchmarks/tracker_replay.py compare /tmp/a.pkl /tmp/b.pkl

The replay feeds the tracker exactly the recorded frames, so it times the perception alone
(no rendering, no control) and, when the code changes, shows whether any tracked point,
status, message, hole measurement, bottom-face fit or yaw moved, even by one bit.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from relations.names import VIEWS  # noqa: E402

OBJECTS = ("peg", "hole")


def record(task_path: str, trial: int, rep: int, controller: str, path: Path) -> dict:
    """Run the bench's episode (task, trial, rep) and save the tracker's inputs to ``path``."""
    import qpservo.run.runner as runner
    from qpservo.run.bench import episode_seed

    pair = Path(task_path).stem
    rec: dict = {"task": task_path, "frames": []}
    make = runner.make_tracker

    def recording(task, selection, images):
        rec["points"] = {
            o: {v: np.asarray(selection.point(o, v), float).copy() for v in VIEWS} for o in OBJECTS
        }
        rec["support"] = {
            o: {v: [tuple(map(float, p)) for p in getattr(selection, o)[v].chosen.support]
                for v in VIEWS}
            for o in OBJECTS
        }  # fmt: skip
        rec["images0"] = {k: v.copy() for k, v in images.items()}
        tracker = make(task, selection, images)
        update = tracker.update

        def update_recorded(imgs):
            rec["frames"].append({k: v.copy() for k, v in imgs.items()})
            return update(imgs)

        tracker.update = update_recorded
        return tracker

    runner.make_tracker = recording
    try:
        opts = runner.EpisodeOptions(
            seed=episode_seed(pair, trial, rep),
            trial=trial,
            controller=controller,
            video=False,
            progress=False,
            plots=False,
        )
        report = runner.run_episode(task_path, out_dir=None, options=opts)
    finally:
        runner.make_tracker = make
    with open(path, "wb") as f:
        pickle.dump(rec, f, protocol=5)
    return {"episode": f"{pair}-t{trial}-r{rep}-{controller}", "success": report.get("success"),
            "frames": len(rec["frames"])}  # fmt: skip


class _Selection:
    """The recorded selection: its points and supporting candidates."""

    def __init__(self, rec: dict) -> None:
        self._points = rec["points"]
        for o in OBJECTS:
            sup = rec["support"][o]
            setattr(
                self,
                o,
                {v: SimpleNamespace(chosen=SimpleNamespace(support=tuple(sup[v]))) for v in sup},
            )

    def point(self, obj: str, view: str) -> np.ndarray:
        return self._points[obj][view].copy()


def replay(rec: dict, reps: int, *, regions_px: float | None = None) -> tuple[list[dict], dict]:
    """Every frame through a fresh EpisodeTracker, ``reps`` times: (the outputs of the last
    pass, the timing figures: CPU and wall time per frame, best of the passes).
    ``regions_px``: each frame blanked outside the boxes the tracker said it would read
    (``read_regions(motion_px=regions_px)``), as a camera's region read-out returns it."""
    from qpservo.perception.read_region import blank_outside
    from qpservo.run.peg_tracker import EpisodeTracker
    from qpservo.task.spec import Task

    task = Task.from_yaml(rec["task"])
    cpu, wall = [], []
    log: list[dict] = []
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.process_time()
        tr = EpisodeTracker(task, _Selection(rec), rec["images0"])
        log = []
        area = []
        for imgs in rec["frames"]:
            if regions_px is not None:
                boxes = tr.read_regions(motion_px=regions_px) or {}
                imgs = {v: im if boxes.get(v) is None else blank_outside(im, boxes[v])
                        for v, im in imgs.items()}  # fmt: skip
                area += [1.0 if b is None else (b[2] - b[0]) * (b[3] - b[1]) / im.size * 3
                         for b, im in ((boxes.get(v), imgs[v]) for v in VIEWS)]  # fmt: skip
            peg = tr.update(imgs)
            states = {
                v: {o: (s.uv.copy(), s.status, s.fb_error_px, s.n_support, s.message)
                    for o, s in d.items()}
                for v, d in tr.tracker.last.items()
            }  # fmt: skip
            log.append(
                {
                    "peg": {s: None if p is None else p.copy() for s, p in peg.items()},
                    "hole": {s: p.copy() for s, p in tr.hole.items()},
                    "states": states,
                    "yaw": tr.relative_yaw(),
                    "faces": {s: tr.tracker.peg_face(s) for s in VIEWS},
                }
            )
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - t0)
    n = max(len(rec["frames"]), 1)
    return log, {
        "frames": len(rec["frames"]),
        "cpu_ms_per_frame": 1e3 * min(cpu) / n,
        "wall_ms_per_frame": 1e3 * min(wall) / n,
        "hole_measurements": tr.hole_measurements,
        "reps": reps,
        "read_fraction_mean": float(np.mean(area)) if area else 1.0,
    }


def _same(a, b) -> bool:
    """Exact equality of nested outputs (arrays bit for bit, NaN equal to NaN)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return a is not None and b is not None and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b):
        return True
    return a == b


def compare(a: list[dict], b: list[dict]) -> dict:
    """Which frames' outputs differ (any field, any bit)."""
    differ = [i for i, (x, y) in enumerate(zip(a, b, strict=False)) if not _same(x, y)]
    return {"frames": [len(a), len(b)], "differing_frames": differ}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="run an episode, save the tracker's inputs")
    r.add_argument("task")
    r.add_argument("--trial", type=int, default=1)
    r.add_argument("--rep", type=int, default=0)
    r.add_argument("--controller", default="adaptive")
    r.add_argument("--rec", type=Path, required=True, help="recording to write (pickle)")
    p = sub.add_parser("replay", help="time the tracker on a recording")
    p.add_argument("rec", type=Path)
    p.add_argument("--reps", type=int, default=1)
    p.add_argument("--out", type=Path, help="write the outputs (pickle) for compare")
    p.add_argument(
        "--regions",
        type=float,
        metavar="MOTION_PX",
        help="blank each frame outside the tracker's read regions (a point moving up to "
        "MOTION_PX a frame), as a region read-out camera returns it",
    )
    p.add_argument("--json", type=Path, help="write the figures to this JSON file")
    c = sub.add_parser("compare", help="two replays' outputs, frame by frame")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    c.add_argument("--json", type=Path)
    args = ap.parse_args()
    if args.cmd == "record":
        fig = record(args.task, args.trial, args.rep, args.controller, args.rec)
        print(f"recorded {fig['episode']}: {fig['frames']} frames, success {fig['success']}")
        return
    if args.cmd == "replay":
        with open(args.rec, "rb") as f:
            rec = pickle.load(f)
        log, fig = replay(rec, max(1, args.reps), regions_px=args.regions)
        fig["recording"] = str(args.rec)
        print(
            f"{args.rec.name}: {fig['frames']} frames, {fig['cpu_ms_per_frame']:.1f} ms CPU a "
            f"frame ({fig['wall_ms_per_frame']:.1f} ms wall, best of {fig['reps']}), "
            f"{fig['hole_measurements']} hole measurements, "
            f"{100 * fig['read_fraction_mean']:.0f} % of each frame read"
        )
        if args.out:
            with open(args.out, "wb") as f:
                pickle.dump(log, f, protocol=5)
    else:
        with open(args.a, "rb") as fa, open(args.b, "rb") as fb:
            fig = compare(pickle.load(fa), pickle.load(fb))
        d = fig["differing_frames"]
        print(f"{fig['frames']} frames; {len(d)} differing {d[:10]}")
    if args.json:
        args.json.write_text(json.dumps(fig, indent=2), encoding="utf-8")


if __name__ == "__main__":
    main()
