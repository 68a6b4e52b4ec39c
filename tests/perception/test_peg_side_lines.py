"""The peg's side lines (``peg_outline.side_lines``) on learned masks: a bump of a few px
along a gripper finger (the U-Net's stray pixels) must not tilt a side, and on clean
masks the lines are the same as before the fit was made robust to it.

The rendered views are crops of the start frames (``sim.world``, seed 0, light x1.0,
640x480) saved in ``data/``: the image and the U-Net's cleaned peg mask
(``perception.segmenter: unet``, the shipped model, edge refinement on). The HSV mask of
the same crop is the reference: its lines are within 0.5 px of the true sides' at the
bottom (``benchmarks/seg_light_bench.py`` puts its peg point 0.1-1.2 px from the truth).
"""

from pathlib import Path

import cv2
import numpy as np
import pytest

from qpservo.perception.geometry import Line
from qpservo.perception.peg_outline import side_lines
from qpservo.perception.segmentation import segment_object
from qpservo.task.spec import Task

DATA = Path(__file__).parent / "data"
IMAGE_SIZE = (640, 480)  # (width, height) of the frames the crops come from [px]

# crop name -> (task, the crop's corner (u, v) in the frame [px])
CROPS = {
    "peg_cylinder1_left": ("cylinder", (358, 61)),
    "peg_square1_right": ("square", (384, 64)),
}

# side_lines of the HSV contours before the fit was made robust (main at f5a6841):
# ((left point, left direction, left corner), (right ...)) [px]
BEFORE_HSV = {
    "peg_cylinder1_left": (
        ((382.49020386, 142.46800232), (-0.05830837, 0.99829862), (381.74908866, 155.15664879)),
        ((425.04779053, 125.04364777), (-0.09264357, 0.99569934), (421.96378069, 158.18946081)),
    ),
    "peg_square1_right": (
        ((411.31552124, 134.97677612), (-0.08293458, 0.99655499), (408.29873664, 171.22693782)),
        ((464.19311523, 150.07104492), (-0.13389825, 0.99099508), (462.83552038, 160.11874737)),
    ),
}


def _contours(name: str) -> tuple[np.ndarray, np.ndarray]:
    """The peg's sub-pixel outer contours (N, 2) in frame pixels: (U-Net, HSV)."""
    pair, off = CROPS[name]
    task = Task.from_yaml(f"tasks/{pair}.yaml")
    rgb = np.ascontiguousarray(cv2.imread(str(DATA / f"{name}_rgb.png"))[:, :, ::-1])
    raw = cv2.imread(str(DATA / f"{name}_unet.png"), cv2.IMREAD_GRAYSCALE)
    unet = segment_object(rgb, "peg", task.perception, raw=raw).outer
    hsv = segment_object(rgb, "peg", task.perception).outer
    return unet + off, hsv + off


def _u_at(line: Line, v: np.ndarray) -> np.ndarray:
    """The line's column [px] at rows v (K,)."""
    return line.point[0] + (v - line.point[1]) * line.direction[0] / line.direction[1]


@pytest.mark.parametrize("name", sorted(CROPS))
def test_learned_mask_sides_match_the_hsv_sides(name):
    """Within 1 px of the HSV mask's sides over the lower 40 px of each side (where the
    bottom corners are found), and the same rough corners within 1.5 px. Before: the
    cylinder view raised "no two straight sides converging downwards"; the square view
    took a finger's edge as its right side (35 px off at the top, its corner 35 px high).
    """
    unet, hsv = _contours(name)
    got = side_lines(unet, image_size=IMAGE_SIZE, bridge_dents=True)
    ref = side_lines(hsv, image_size=IMAGE_SIZE)
    for (line, corner), (line_ref, corner_ref) in zip(got, ref, strict=True):
        v = np.linspace(corner_ref[1] - 40.0, corner_ref[1], 9)
        assert np.abs(_u_at(line, v) - _u_at(line_ref, v)).max() < 1.0
        assert np.hypot(*(corner - corner_ref)) < 1.5


@pytest.mark.parametrize("name", sorted(CROPS))
def test_clean_mask_sides_unchanged(name):
    """On the HSV masks of the same views the lines and corners are those of the fit on
    the raw hull edges (stored above), with the dent bridging on too (the loop turns it on
    for learned masks only): the same columns over each side's lower 40 px and the same
    corners within 0.02 px. (They were equal to float32 rounding; the peg's outline
    measured by area against a dark background, ``subpixel.object_edges``, has since
    moved the cylinder view's right side by up to 0.012 px.)"""
    _, hsv = _contours(name)
    got = side_lines(hsv, image_size=IMAGE_SIZE, bridge_dents=True)
    for (line, corner), (p, d, c) in zip(got, BEFORE_HSV[name], strict=True):
        before = Line(np.array(p), np.array(d))
        v = np.linspace(c[1] - 40.0, c[1], 9)
        assert np.abs(_u_at(line, v) - _u_at(before, v)).max() < 0.02
        np.testing.assert_allclose(corner, c, atol=0.02)


def _polyline(verts: list[tuple[float, float]], step: float = 0.5) -> np.ndarray:
    """A closed contour (N, 2) sampled every ``step`` px along the polygon ``verts``."""
    out = []
    for a, b in zip(verts, verts[1:] + verts[:1], strict=True):
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(int(np.ceil(np.hypot(*(b - a)) / step)), 1)
        out.append(a + (b - a) * (np.arange(n)[:, None] / n))
    return np.concatenate(out)


def test_bump_on_a_side_does_not_tilt_it():
    """Closed form: a trapezoid's straight sides (converging downwards) with a 4 px
    triangular bump sticking out of the right side's upper third (a finger's edge in a
    learned mask): the right line is the true side within 0.01 px, as without the bump.
    (The fit before passed this one too: its side refit drops the points off the hull
    edge. The rendered views above are the cases it failed.)"""
    left = [(100.0, 100.0), (104.0, 300.0)]
    right = [(156.0, 300.0), (160.0, 100.0)]
    top_right, bottom_right = np.array(right[1]), np.array(right[0])
    true_right = Line(top_right, (bottom_right - top_right) / np.hypot(*(bottom_right - top_right)))
    on_side = [top_right + t * (bottom_right - top_right) for t in (0.25, 0.30, 0.35)]
    bump = [tuple(on_side[0]), tuple(on_side[1] + (4.0, 0.0)), tuple(on_side[2])]
    plain = _polyline(left + right)
    bumped = _polyline(left + right[:1] + bump[::-1] + right[1:])
    for contour in (plain, bumped):
        (_, _), (line, _) = side_lines(contour, bridge_dents=True)
        v = np.array([120.0, 200.0, 300.0])
        assert np.abs(_u_at(line, v) - _u_at(true_right, v)).max() < 0.01
