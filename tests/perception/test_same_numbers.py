"""The tracker's faster paths compute the same numbers as the plain ones, bit for bit.

Each shortcut (one LK pass for both objects, masks without contours, contours left
unrefined where they are not read, the per-coordinate polyline distance, the cylinder's
arc for all points at once, the bottom-face model's per-x cache) is checked against the
plain formulation it replaces, with exact equality: the episode's results must not move.
"""

import numpy as np

from qpservo.perception.geometry import Line, apply_homography, polyline_distance
from qpservo.perception.observe import observe
from qpservo.perception.peg import _arc_across
from qpservo.perception.peg_projective import _BottomFace
from qpservo.perception.segmentation import object_mask, segment_object
from qpservo.perception.tracking import StereoTracker, to_gray
from qpservo.selectors import GeometricSelector
from qpservo.settings import PerceptionSettings
from qpservo.task.spec import Task
from qpservo.testing.synth import LEFT, RIGHT, Scene, render

TASK = Task.from_yaml("tasks/square.yaml")


def _images(xy, z):
    sc = Scene(shape="square", peg_xy=xy, peg_bottom_z=z)
    return {
        v: render(sc, cam, seed=k)[0]
        for k, (v, cam) in enumerate((("left", LEFT), ("right", RIGHT)))
    }


def test_one_lk_pass_gives_each_object_the_result_of_its_own_pass():
    first = _images((0.01, -0.005), 0.12)
    obs = observe(TASK, first)
    sel = GeometricSelector().select(TASK, None, observation=obs)
    tr = StereoTracker(TASK, sel, first, planes={v: obs[v].plane for v in ("left", "right")})
    nxt = _images((0.0095, -0.0047), 0.118)
    for v in ("left", "right"):
        gray = to_gray(nxt[v])
        sets = {o: np.vstack([tr.uv[v][o][None], tr.support[v][o]]) for o in ("peg", "hole")}
        steps = tr._lk_steps(v, gray)  # (drops the supporting points that failed)
        for o, pts in sets.items():
            # the object's points alone through LK, as before the joint pass
            new, ok, fb = tr.lk.track(tr.prev[v], gray, pts)
            pred, state = steps[o]
            assert ok[0] and pred is not None
            assert np.array_equal(pred, new[0]) and state.fb_error_px == float(fb[0])
            assert state.n_support == int(ok[1:].sum())


def test_masks_and_unrefined_contours_are_those_of_the_full_segmentation():
    img = _images((0.01, -0.005), 0.12)["left"]
    st = TASK.perception
    plain = PerceptionSettings(**{**st.model_dump(), "subpixel_contours": False})
    for name in ("peg", "hole"):
        full = segment_object(img, name, st)
        assert np.array_equal(object_mask(img, name, st), full.mask)
        on_edge = segment_object(img, name, plain)
        part = segment_object(img, name, st, refine_outer=False, refine_inner=False)
        assert np.array_equal(part.mask, full.mask)
        assert np.array_equal(part.outer, on_edge.outer)
        assert all(np.array_equal(a, b) for a, b in zip(part.inner, on_edge.inner, strict=True))
        rim_only = segment_object(img, name, st, refine_outer=False)
        assert all(np.array_equal(a, b) for a, b in zip(rim_only.inner, full.inner, strict=True))
        assert not np.array_equal(full.outer, on_edge.outer)  # the refinement did something


def _polyline_distance_stacked(pts, verts):
    """The (N, K-1, 2) formulation the per-coordinate one replaced."""
    p, d = verts[:-1], np.diff(verts, axis=0)
    rel = pts[:, None, :] - p[None]
    t = np.clip((rel * d).sum(axis=2) / np.maximum((d * d).sum(axis=1), 1e-12), 0, 1)
    off = rel - t[..., None] * d
    return np.sqrt((off * off).sum(axis=2).min(axis=1))


def test_polyline_distance_is_the_stacked_formula_and_the_closed_form():
    rng = np.random.default_rng(0)
    for k in range(300):
        pts = rng.normal(size=(rng.integers(1, 50), 2)) * 200
        verts = rng.normal(size=(rng.integers(2, 30), 2)) * 200
        if k % 5 == 0 and len(verts) > 2:
            verts[1] = verts[2]  # a zero-length segment
        got = polyline_distance(pts, verts)
        assert np.array_equal(got, _polyline_distance_stacked(pts, verts))
        # independent: distance to each segment by projection, the smallest
        ref = np.full(len(pts), np.inf)
        for a, b in zip(verts[:-1], verts[1:], strict=True):
            d = b - a
            t = np.clip(((pts - a) @ d) / max(d @ d, 1e-12), 0, 1)
            ref = np.minimum(ref, np.linalg.norm(pts - (a + t[:, None] * d), axis=1))
        assert np.allclose(got, ref, rtol=1e-12, atol=1e-9)
    h = rng.normal(size=(3, 3))
    x = np.c_[pts, np.ones(len(pts))] @ h.T
    assert np.array_equal(apply_homography(h, pts), x[:, :2] / x[:, 2:])


def test_the_cylinders_arc_for_all_points_is_the_per_point_computation():
    rng = np.random.default_rng(1)
    left = Line(np.array([300.0, 100.0]), np.array([0.05, 1.0]) / np.hypot(0.05, 1.0))
    right = Line(np.array([360.0, 100.0]), np.array([-0.04, 1.0]) / np.hypot(0.04, 1.0))
    axis_dir = (left.direction + right.direction) / np.linalg.norm(left.direction + right.direction)
    n_axis = np.array([-axis_dir[1], axis_dir[0]])
    chain = np.c_[rng.uniform(290, 370, 80), rng.uniform(180, 200, 80)]
    s = chain @ axis_dir
    ts, ss, ws = _arc_across(chain, s, left, right, n_axis)
    t_l, s_l, w_l = [], [], []
    for p, sp in zip(chain, s, strict=True):  # the loop it replaced
        row = Line(p, n_axis)
        pl, pr = left.intersect(row), right.intersect(row)
        w_loc = 0.5 * np.hypot(*(pr - pl))
        tt = (p - 0.5 * (pl + pr)) @ ((pr - pl) / (2 * w_loc))
        if abs(tt) < 0.92 * w_loc:
            t_l.append(tt / w_loc), s_l.append(sp), w_l.append(w_loc)
    assert 10 < len(ts) < len(chain)  # some points outside the sides are dropped
    assert np.array_equal(ts, t_l) and np.array_equal(ss, s_l) and np.array_equal(ws, w_l)
    parallel = Line(np.array([0.0, 0.0]), n_axis)
    assert len(_arc_across(chain, s, parallel, right, n_axis)[0]) == 0


def test_the_bottom_face_computes_each_solutions_arc_once_and_only_for_that_solution():
    rng = np.random.default_rng(2)
    h = np.array([[20.0, 2.0, 320.0], [1.0, 12.0, 240.0], [0.0, 0.002, 1.0]])
    left = Line(np.array([290.0, 200.0]), np.array([0.0, 1.0]))
    right = Line(np.array([350.0, 200.0]), np.array([0.0, 1.0]))
    axis = Line(np.array([320.0, 200.0]), np.array([0.0, 1.0]))
    chain = np.c_[np.linspace(295, 345, 30), 250 + rng.normal(0, 0.3, 30)]
    face = _BottomFace(chain, 4, h, left, right, axis)
    x = np.array([0.1, 0.2, 1.4, 0.3])
    first = face.lower_arc(x)
    assert face.lower_arc(x.copy()) is first  # the same x: the answer computed before
    moved = x + np.array([0.0, 0.0, 0.0, 1e-9])
    other = face.lower_arc(moved)
    fresh = _BottomFace(chain, 4, h, left, right, axis)
    for got, y in ((first, x), (other, moved)):  # each equal to an uncached computation
        ref = fresh.lower_arc(y)
        assert np.array_equal(got[0], ref[0]) and got[1:] == ref[1:]
        fresh._arcs.clear()
    assert np.array_equal(face.resid(x), fresh.resid(x))
