"""One full ``qpservo run`` per reply style against the loopback server (by hand, slow).

    PYTHONPATH=$PWD MUJOCO_GL=egl nice -n 10 .venv/bin/python tests/selectors/run_styles.py \
        [--styles paper,vision,...] [--out runs/styles] [--json runs/styles/styles.json]

Each style runs the CLI as a user would (``qpservo run tasks/cylinder.yaml --selector llm
--no-video``, QPSERVO_LLM_* pointing at a fake server on 127.0.0.1), one at a time.
Besides the styles of ``fake_models.STYLES`` there are failure modes: ``html`` (every
reply an HTML page), ``truncated`` (cut-off JSON) and ``dead`` (the server never
answers). Prints one line per run: exit code, success, selector used, fallback.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from fake_models import STYLES, StyleModel  # noqa: E402
from fake_openai import FakeOpenAI, Scripted  # noqa: E402

from qpservo.perception.observe import observe  # noqa: E402
from qpservo.run.runner import open_world  # noqa: E402
from qpservo.task.spec import Task  # noqa: E402

FAILURES = {
    "html": Scripted(
        raw=b"<html><body><h1>502 Bad Gateway</h1></body></html>", content_type="text/html"
    ),
    "truncated": Scripted(raw=b'{"id": "c", "choices": [{"message": {"content": "peg_feat'),
    "dead": Scripted(delay_s=120.0),
}


def first_frame(task: Task):
    world = open_world("sim", task, seed=0, trial=1)
    try:
        world.set_gripper(True)
        left, right = world.capture()
    finally:
        world.close()
    return observe(task, {"left": left, "right": right})


def run_one(style: str, obs, task_file: Path, out: Path) -> dict:
    if style in FAILURES:
        f = FAILURES[style]
        script, models = (lambda r, n: f), (f if style == "dead" else ("fake",))
    else:
        script, models = StyleModel(style, obs), ("fake",)
    with FakeOpenAI(script, models=models) as srv:
        env = {**os.environ, "QPSERVO_LLM_BASE_URL": srv.base_url, "QPSERVO_LLM_MODEL": "fake"}
        cmd = [
            sys.executable,
            "-m",
            "qpservo.cli.main",
            "run",
            str(task_file),
            "--selector",
            "llm",
            "--no-video",
            "--quiet",
            "--out",
            str(out / style),
        ]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
    (out / style / "summary.txt").write_text(proc.stdout + proc.stderr[-2000:])
    rep = json.loads((out / style / "report.json").read_text())
    return {
        "style": style,
        "exit": proc.returncode,
        "success": rep.get("success"),
        "selector_used": rep.get("selector_used"),
        "fallback": (rep.get("selector_fallback") or [None])[0],
        "requests": len(srv.requests),
        "wall_s": round(wall, 1),
        "summary_mentions_gif": "episode.gif" in proc.stdout,
        "summary_selector_row": next(
            (ln.strip() for ln in proc.stdout.splitlines() if ln.startswith("│ selector")), None
        ),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--styles", default=",".join([*STYLES, *FAILURES]))
    ap.add_argument("--out", default="runs/styles")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    base = Path("tasks/cylinder.yaml")
    vision_file = out / "cylinder-vision.yaml"
    vision_file.write_text(base.read_text() + "selector:\n  images: true\n")
    obs = first_frame(Task.from_yaml(base))
    rows = []
    for style in args.styles.split(","):
        task_file = vision_file if style == "vision" else base
        row = run_one(style, obs, task_file, out)
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
