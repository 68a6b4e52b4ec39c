"""The tracker reads only the regions it names: on frames that are 0 outside them it gives
the same numbers, bit for bit, as on whole frames (so a camera may read out only those)."""

import cv2
import numpy as np
import pytest

from qpservo.perception.observe import observe
from qpservo.perception.read_region import blank_outside, check_box, lk_reach_px, read_box
from qpservo.perception.tracking import LKTracker, StereoTracker
from qpservo.selectors import GeometricSelector
from qpservo.settings import PerceptionSettings
from qpservo.task.spec import Task
from qpservo.testing.synth import LEFT, RIGHT, Scene, render

VIEWS = ("left", "right")


def _texture(seed: int, size=(480, 640)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    g = rng.integers(0, 256, size=(size[0] // 4, size[1] // 4), dtype=np.uint8)
    return cv2.GaussianBlur(cv2.resize(g, size[::-1], interpolation=cv2.INTER_CUBIC), (5, 5), 1.5)


@pytest.mark.parametrize("levels", [1, 3])
def test_lk_reads_nothing_past_its_reach(levels):
    """LK on frames blanked past ``lk_reach_px`` tracks exactly as on whole frames; blanked
    at half the reach it does not (the bound is needed, not merely enough)."""
    st = PerceptionSettings(lk_levels=levels)
    lk = LKTracker(st)
    prev = _texture(1)
    cur = np.roll(prev, (2, 3), axis=(0, 1))  # the scene moved by (3, 2) px
    pts = np.array([[320.0, 240.0], [300.5, 251.25], [341.0, 229.0]])
    reach = lk_reach_px(st.lk_win_px, levels)
    ref = lk.track(prev, cur, pts)

    def blanked(r):
        lo, hi = pts.min(0) - r - 4, pts.max(0) + r + 4  # 4: the motion
        box = (int(lo[0]), int(lo[1]), int(np.ceil(hi[0])) + 1, int(np.ceil(hi[1])) + 1)
        return lk.track(blank_outside(prev, box), blank_outside(cur, box), pts)

    same = blanked(reach)
    for a, b in zip(ref, same, strict=True):
        assert np.array_equal(a, b)
    short = blanked(reach // 2)
    assert not np.array_equal(ref[0], short[0])


def test_read_box_covers_windows_and_lk_reach_and_gives_up_on_most_of_the_image():
    windows = [(np.array([300.0, 200.0]), 50), (np.array([330.0, 260.0]), 60)]
    lk = np.array([[300.0, 200.0], [310.0, 190.0], [330.0, 260.0]])
    box = read_box(windows, lk, (640, 480), lk_reach=30, motion_px=8)
    assert box is not None
    x0, y0, x1, y1 = box
    assert x0 <= 300 - 58 and y0 <= 200 - 58 and x1 >= 330 + 68 and y1 >= 260 + 68
    assert x0 % 8 == 0 and y0 % 8 == 0
    assert read_box(windows, lk, (640, 480), lk_reach=200, motion_px=8) is None  # most of it
    assert read_box(windows, lk * np.nan, (640, 480), lk_reach=30, motion_px=8) is None


def test_bad_boxes_are_refused_with_what_is_wrong():
    with pytest.raises(ValueError, match="not inside the 640x480 image"):
        check_box((10, 10, 700, 20), (640, 480))
    with pytest.raises(ValueError, match="x0 < x1"):
        check_box((30, 10, 20, 20), (640, 480))
    with pytest.raises(ValueError, match=r"\(x0, y0, x1, y1\)"):
        check_box((1, 2, 3), (640, 480))
    with pytest.raises(ValueError, match="levels"):
        lk_reach_px(21, -1)


def _frames(shape, path):
    for xy, z in path:
        sc = Scene(shape=shape, peg_xy=xy, peg_bottom_z=z)
        yield {
            v: render(sc, cam, seed=k)[0]
            for k, (v, cam) in enumerate(zip(VIEWS, (LEFT, RIGHT), strict=True))
        }


def _states(tr):
    return {
        v: {o: (s.uv.copy(), s.status, s.message) for o, s in d.items()} for v, d in tr.last.items()
    }


@pytest.mark.parametrize("shape", ["cylinder", "square"])
def test_the_tracker_on_its_read_regions_gives_the_numbers_of_whole_frames(shape):
    task = Task.from_yaml(f"tasks/{shape}.yaml")
    path = [((0.01 - 0.0008 * k, -0.005 + 0.0004 * k), 0.12 - 0.0015 * k) for k in range(12)]
    frames = list(_frames(shape, path))
    obs = observe(task, frames[0])
    sel = GeometricSelector().select(task, None, observation=obs)
    planes = {v: obs[v].plane for v in VIEWS}
    whole = StereoTracker(task, sel, frames[0], planes=planes)
    part = StereoTracker(task, sel, frames[0], planes=planes)
    read = []
    for imgs in frames[1:]:
        boxes = part.read_regions(motion_px=16)
        assert boxes is not None
        read += [b for b in boxes.values() if b is not None]
        part.update(
            {v: imgs[v] if boxes[v] is None else blank_outside(imgs[v], boxes[v]) for v in VIEWS}
        )
        whole.update(imgs)
        a, b = _states(whole), _states(part)
        for v in VIEWS:
            for o in ("peg", "hole"):
                assert np.array_equal(a[v][o][0], b[v][o][0]) and a[v][o][1:] == b[v][o][1:]
        assert whole.peg_face("left") is None or np.array_equal(
            whole.peg_face("left"), part.peg_face("left")
        )
    assert read, "no frame was read as a region"
    assert max((b[2] - b[0]) * (b[3] - b[1]) for b in read) < 0.6 * 640 * 480


def test_a_fast_point_gets_whole_frames():
    task = Task.from_yaml("tasks/cylinder.yaml")
    frames = list(_frames("cylinder", [((0.01, -0.005), 0.12), ((0.0, 0.005), 0.10)]))
    obs = observe(task, frames[0])
    sel = GeometricSelector().select(task, None, observation=obs)
    tr = StereoTracker(task, sel, frames[0], planes={v: obs[v].plane for v in VIEWS})
    tr.update(frames[1])  # a jump of ~1.5 cm
    assert tr.last_motion_px > 8
    assert tr.read_regions(motion_px=16) is None
