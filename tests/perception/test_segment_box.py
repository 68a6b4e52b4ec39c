"""segment_object cleans a mask up in the box around its pixels: the same mask, area and
contours as cleaning the whole frame (HSV thresholds on a render, with speckle added)."""

import numpy as np

from qpservo.perception.segmentation import (
    _largest_clean_component,
    clean_mask,
    contours_of,
    hsv_mask,
    largest_component,
)
from qpservo.settings import PerceptionSettings


def test_the_box_gives_the_whole_frames_component():
    from qpservo.task.spec import Task
    from sim.dataset import TEST_SEED_BASE, StereoRenderer

    r = StereoRenderer(Task.from_yaml("tasks/hexagon.yaml"), size=(320, 240))
    img, _, _ = r.render(TEST_SEED_BASE + 901, "nominal")
    r.world.close()
    st = PerceptionSettings()
    rng = np.random.default_rng(0)
    for ranges in (st.peg_hsv, st.hole_hsv):
        raw = hsv_mask(img, ranges)
        speckled = raw.copy()
        speckled[rng.integers(0, 240, 40), rng.integers(0, 320, 40)] = 255
        speckled[0, :5] = speckled[-3:, -1] = 255  # at the frame's edges
        for m in (raw, speckled, np.zeros_like(raw)):
            for k in (1, 3, 5):
                ref, area = largest_component(clean_mask(m, kernel_px=k))
                box, a, off = _largest_clean_component(m, kernel_px=k)
                full = np.zeros(m.shape, bool)
                full[off[1] : off[1] + box.shape[0], off[0] : off[0] + box.shape[1]] = box
                np.testing.assert_array_equal(full, ref)
                assert a == area
                if area:
                    o1, i1 = contours_of(ref)
                    o2, i2 = contours_of(box)
                    np.testing.assert_array_equal(o2 + off, o1)
                    assert len(i1) == len(i2)
