"""Every script in examples/ runs to the end (the episode one at a small image size)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
ARGS = {"run_episode.py": ["--size", "320x240"]}


def test_there_are_examples():
    assert len(EXAMPLES) >= 3


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(script, tmp_path):
    args = ARGS.get(script.name, [])
    if script.name == "run_episode.py":
        args += ["--out", str(tmp_path / "run")]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "PYTHONPATH": str(ROOT)}
    res = subprocess.run(
        [sys.executable, str(script), *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip(), "an example prints what it shows"
    if script.name == "run_episode.py":
        assert "success True" in res.stdout
        assert (tmp_path / "run" / "report.json").is_file()
