"""End to end: a real episode (MuJoCo world, servo, QP) with the llm selector talking to
the loopback server, which answers as a reasoning model that picks points by number.

One episode only (~20 s of CPU): the reply styles differ in the selector, which
test_llm_styles.py checks on rendered images; ``run_styles.py`` runs one full episode
per style by hand.
"""

import json

from fake_models import StyleModel
from fake_openai import FakeOpenAI

from qpservo.perception.observe import observe
from qpservo.run.runner import EpisodeOptions, open_world, run_episode_file
from qpservo.run.summary import print_summary
from qpservo.task.spec import Task

OPTS = EpisodeOptions(image_size=(320, 240), progress=False, video=False, seed=0)


def small_llm_task(url: str) -> Task:
    t = Task.from_yaml("tasks/cylinder.yaml")
    sel = t.selector.model_copy(update={"backend": "llm", "base_url": url, "model": "fake"})
    return t.model_copy(update={"params": {k: v / 2 for k, v in t.params.items()}, "selector": sel})


def first_frame_observation(task: Task):
    """What the model's answers are based on: the episode's first stereo pair."""
    world = open_world("sim", task, seed=0, trial=1, image_size=(320, 240))
    try:
        world.set_gripper(True)
        left, right = world.capture()
    finally:
        world.close()
    return observe(task, {"left": left, "right": right})


def test_episode_with_a_reasoning_model_succeeds(tmp_path, capsys):
    with FakeOpenAI(lambda r, n: None) as srv:
        task = small_llm_task(srv.base_url)
        srv.script = StyleModel("reasoning", first_frame_observation(task))
        report = run_episode_file(task, out_dir=tmp_path, options=OPTS)
    assert report["status"] == "ok", report["stop_reason"]
    assert report["success"] is True
    assert report["selector_used"] == "llm" and report["selector_fallback"] == []
    assert report["selector"]["backend"] == "llm" and not report["selector"]["notes"]
    assert len(srv.requests) == 5
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert on_disk["selector_used"] == "llm"
    print_summary(report, tmp_path, video=False)
    out = capsys.readouterr().out
    assert "SUCCESS" in out and "fell back" not in out and "│ selector" in out
    assert "episode.gif" not in out
