"""``--viewer rerun:FILE.rrd``: a real episode's recording, written offline and read back.

The episode is the real runner on the ur_rtde double with rendered images (no MuJoCo): the
frame hook logs both views, the points, the regions, the error curves, the joints and the
phase; the test reads the .rrd with rerun's own reader.
"""

from __future__ import annotations

import sys

import cv2
import numpy as np
import pytest

from qpservo.run.runner import EpisodeOptions, run_episode
from qpservo.run.viewer import ViewerSpec, ViewerUnavailable, open_viewer
from qpservo.task.spec import Task
from qpservo.testing import synth
from qpservo.testing.ur_rtde_double import Double, FakeVideoCapture, install, virtual_time

Q0 = np.array([1.7868, -1.4106, 1.529, -1.6892, -1.5708, 0.216])


def test_spec_parsing():
    assert ViewerSpec.parse("rerun") == ViewerSpec("rerun", None)
    assert ViewerSpec.parse("rerun:out/run.rrd") == ViewerSpec("rerun", "out/run.rrd")
    with pytest.raises(ValueError, match="rerun or rerun:FILE.rrd"):
        ViewerSpec.parse("viser")
    with pytest.raises(ValueError, match=r"\.rrd"):
        ViewerSpec.parse("rerun:run.mp4")


def test_missing_rerun_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)
    with pytest.raises(ViewerUnavailable, match=r"qpservo\[viewer\]"):
        open_viewer("rerun:x.rrd")


def _values(column) -> list:
    """A column as Python values; the duration timeline as integer nanoseconds."""
    import pyarrow as pa

    if pa.types.is_duration(column.type):
        return column.cast(pa.int64()).to_pylist()
    return column.to_pylist()


def _rows(path) -> dict[str, list]:
    from rerun.chunk import RrdReader

    rows: dict[str, list] = {}
    for chunk in RrdReader(str(path)).stream():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if n not in ("log_time", "rerun.controls.RowId")]
        cols = {n: _values(batch.column(n)) for n in names}
        got = [{n: cols[n][i] for n in names} for i in range(batch.num_rows)]
        rows.setdefault(chunk.entity_path, []).extend(got)
    return rows


def test_recording_written_offline_and_read_back(monkeypatch, tmp_path):
    pytest.importorskip("rerun")
    scene = synth.Scene()
    views = {
        "left": synth.render(scene, synth.LEFT, seed=1)[0],
        "right": synth.render(scene, synth.RIGHT, seed=2)[0],
    }
    install(monkeypatch, Double(Q0))
    virtual_time(monkeypatch)
    monkeypatch.setattr(
        cv2, "VideoCapture", lambda src: FakeVideoCapture(views["left" if src == 0 else "right"])
    )
    task = Task.from_yaml("tasks/cylinder.yaml")
    task = task.model_copy(
        update={"hardware": task.hardware.model_copy(update={"robot_host": "192.0.2.10"})}
    )
    rrd = tmp_path / "run.rrd"
    opts = EpisodeOptions(
        world="ur_rtde", video=False, progress=False, plots=False, max_time_s=2.5,
        viewer=f"rerun:{rrd}",
    )  # fmt: skip
    report = run_episode(task, out_dir=tmp_path / "out", options=opts)
    assert report["status"] == "failed"  # the images do not follow the arm: it gives up
    rows = _rows(rrd)
    for side in ("left", "right"):
        for entity in ("image", "image/peg", "image/hole", "image/target", "image/region"):
            assert f"/{side}/{entity}" in rows, sorted(rows)
    for j in range(6):
        assert f"/robot/q/j{j}" in rows
    frames = len(rows["/error/left"])
    assert frames >= 5
    assert len(rows["/left/image"]) == (frames + 2) // 3  # every third frame
    times = [r["time"] for r in rows["/error/left"]]
    assert times == sorted(times) and len(set(times)) == frames
    # the image decodes to the camera's size; the hole point is the static one every frame
    blob = np.asarray(rows["/left/image"][0]["EncodedImage:blob"][0], np.uint8)
    assert cv2.imdecode(blob, cv2.IMREAD_COLOR).shape == (480, 640, 3)
    holes = {tuple(np.round(r["Points2D:positions"][0], 3)) for r in rows["/left/image/hole"]}
    assert len(holes) == 1
    assert rows["/phase"][0]["TextLog:text"][0].startswith("phase approach")
    errs = np.array([r["Scalars:scalars"][0] for r in rows["/error/left"]])
    assert np.all(np.isfinite(errs)) and np.all(errs > 0)
