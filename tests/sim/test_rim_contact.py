"""The rim at tight clearance, with scripted true poses (no vision): a centred peg slides in
freely, a peg 0.5 mm off the axis of a 0.5 mm-clearance hole cannot go in under 10 N, and
the descent force excludes the floor impact after release. Also the round bore's shape."""

import math

import numpy as np
import pytest

from qpservo.model.kinematics import RobotModel
from qpservo.task.spec import Task
from qpservo.testing.scripted import goto_true_point
from sim.world import open_world


def _scripted_insertion(task: str, off_mm: float, direction_deg: float, *, trial: int = 1):
    """Hover 10 mm above the rim, ``off_mm`` off the hole's axis towards ``direction_deg``
    (fixture frame), descend 35 mm at 2 cm/s, release; return the success report."""
    w = open_world(task, seed=1, trial=trial, randomize=False)
    try:
        model = RobotModel.from_urdf(w.urdf_path, point_offset=w.true_peg_point_offset)
        hole = w.truth().hole_point
        Rh = w.data.xmat[w.ids.fixture_body].reshape(3, 3)
        a = math.radians(direction_deg)
        off = Rh @ np.array([math.cos(a), math.sin(a), 0.0]) * off_mm * 1e-3
        assert goto_true_point(
            w, model, hole + off + [0, 0, 0.01], tol_m=5e-5, speed_m_s=0.05, timeout_s=10.0
        )
        assert w.truth().contact_force_N == 0.0
        goto_true_point(
            w, model, hole + off + [0, 0, -0.035], tol_m=1e-4, speed_m_s=0.02, timeout_s=3.0
        )
        w.release()
        return w.success()
    finally:
        w.close()


@pytest.mark.parametrize(("off_mm", "direction_deg"), [(0.0, 0.0), (0.3, 90.0)])
def test_a_peg_inside_the_clearance_slides_in_freely(off_mm, direction_deg):
    rep = _scripted_insertion("tasks/cylinder_tight.yaml", off_mm, direction_deg)
    assert rep.success, rep.reasons
    assert rep.max_descent_force_N < 0.5
    # the peg falls ~10 mm onto the hole's floor after release: that impact is not counted
    assert rep.max_force_N > 1.0 > rep.max_descent_force_N


@pytest.mark.parametrize(
    ("task", "direction_deg"),
    [
        ("tasks/cylinder_tight.yaml", 0.0),  # towards a wall box's flat (the easiest way in)
        ("tasks/cylinder_tight.yaml", 2.5),  # towards a corner of the 72-gon
        ("tasks/square_tight.yaml", 90.0),
        ("tasks/hexagon_tight.yaml", 0.0),
    ],
)
def test_a_peg_half_a_millimetre_off_cannot_go_in_under_10_N(task, direction_deg):
    rep = _scripted_insertion(task, 0.5, direction_deg)
    assert rep.max_descent_force_N > 10.0
    assert not rep.success
    assert any("during the descent" in r for r in rep.reasons), rep.reasons


def _bore_radius(m, d, centre: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Distance [m] from the hole's axis to the first wall box along each direction
    ``theta`` (n,) [rad]: where a ray from the axis enters a box's inner face."""
    u = np.stack([np.cos(theta), np.sin(theta)], axis=1)  # (n, 2)
    r = np.full(len(theta), np.inf)
    for g in range(m.ngeom):
        if not m.geom(g).name.startswith("fixture_wall_"):
            continue
        R, half = d.geom_xmat[g].reshape(3, 3), m.geom_size[g]
        normal, along = R[:2, 0], R[:2, 1]  # box x points away from the axis
        inner = d.geom_xpos[g][:2] - normal * half[0] - centre
        cos = u @ normal
        with np.errstate(divide="ignore"):
            hit = np.where(cos > 1e-9, (inner @ normal) / cos, np.inf)
        side = np.abs((np.where(np.isfinite(hit), hit, 0.0)[:, None] * u - inner) @ along)
        r = np.where(np.isfinite(hit) & (side <= half[1]) & (hit < r), hit, r)
    return r


def test_the_round_bore_is_within_0_02_mm_of_round():
    task = Task.from_yaml("tasks/cylinder_tight.yaml")
    w = open_world(task, trial=1, randomize=False)
    try:
        centre = w.data.site_xpos[w.ids.hole_site][:2]
        r = _bore_radius(w.model, w.data, centre, np.linspace(0, 2 * np.pi, 7200, endpoint=False))
        bore = task.hole.size_m / 2
        assert np.all(np.isfinite(r))
        assert r.min() == pytest.approx(bore, abs=1e-7)  # the flats on the bore: no narrower
        assert r.max() - bore < 2e-5  # the corners within 0.02 mm
    finally:
        w.close()


@pytest.mark.parametrize("trial", [2, 3])
def test_keeping_both_views_u_fixed_is_not_descending_the_hole_axis(trial):
    """Why insertion stops servoing u below the rim: the points whose projections keep both
    views' u lie on a line off the hole's axis (true cameras of the paper's trials 2 and 3;
    trial 1's hole sits on the rig's plane of symmetry, where the line is the axis)."""
    w = open_world("tasks/cylinder_tight.yaml", trial=trial, randomize=False)
    try:
        X = np.r_[w.truth().hole_point, 1.0]
        rows = []
        for s in ("left", "right"):
            M = w.true_projection(s)
            z = M[2] @ X
            rows.append((M[0, :3] - (M[0] @ X / z) * M[2, :3]) / z)  # du/dX (3,) [px/m]
        d = np.cross(rows[0], rows[1])
        d /= np.linalg.norm(d)
        drift_mm = 35.0 * np.hypot(d[0], d[1]) / abs(d[2])  # lateral over a 35 mm descent
        assert drift_mm > 0.5  # more than the clearance of the tight tasks
        # finite-difference check of du/dX
        e = np.array([0.0, 0.0, 1e-4])
        M = w.true_projection("right")
        u = [(M[0] @ np.r_[X[:3] + k * e, 1]) / (M[2] @ np.r_[X[:3] + k * e, 1]) for k in (-1, 1)]
        assert (u[1] - u[0]) / 2e-4 == pytest.approx(rows[1][2], rel=1e-4)
    finally:
        w.close()
