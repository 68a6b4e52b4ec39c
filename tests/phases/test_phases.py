"""Phase logic with the real relations parser."""

import numpy as np
import pytest

from qpservo.phases import (
    PhaseError,
    PhaseMachine,
    PhaseSpec,
    equality_target,
    region_target,
)
from qpservo.settings.controller import ControllerSettings

relations = pytest.importorskip("relations")

PARAMS = {"delta": 100, "lateral": 50, "hover": 30}
HOLE = {"left": np.array([300.0, 350.0]), "right": np.array([340.0, 345.0])}
S = ControllerSettings(consistent_targets=False, target_margin_px=10.0)


def spec(name, kind, text, **kw):
    c = relations.compile(text, PARAMS) if text else None
    return PhaseSpec.from_compiled(name, kind, c, **kw)


def test_equality_target_and_region_target_nearest_to_next():
    align = spec("alignment", "alignment", "u_peg = u_hole and v_peg = v_hole - hover")
    peg = {"left": np.array([100.0, 100.0]), "right": np.array([120.0, 90.0])}
    t = equality_target(align, peg, HOLE)
    np.testing.assert_allclose(t, [300, 320, 340, 315])
    approach = spec("approach", "approach", "|u_peg - u_hole| < lateral and v_peg < v_hole - delta")
    r = region_target(approach, t, HOLE, margin_px=10.0)
    # nearest point of {v <= v_hole - 100 - 10, |u - u_hole| <= 50 - 10} to the hover target
    np.testing.assert_allclose(r, [300, 240, 340, 235], atol=1e-6)


def test_partial_equalities_keep_free_coordinates():
    s = spec("a", "alignment", "u_peg = u_hole")
    peg = {"left": np.array([100.0, 123.0]), "right": np.array([120.0, 99.0])}
    np.testing.assert_allclose(equality_target(s, peg, HOLE), [300, 123, 340, 99])


def test_empty_region_is_a_clear_error():
    s = spec("a", "approach", "v_peg < v_hole - 500 and v_peg > v_hole - 400")
    with pytest.raises(PhaseError, match="empty"):
        region_target(s, np.zeros(4), HOLE, margin_px=0.0)


def test_machine_advances_after_dwell_and_reports_timeout():
    phases = [
        spec(
            "approach",
            "approach",
            "|u_peg - u_hole| < lateral and v_peg < v_hole - delta",
            tolerance_px=1.0,
            dwell_s=0.3,
        ),
        spec(
            "alignment",
            "alignment",
            "u_peg = u_hole and v_peg = v_hole - hover",
            tolerance_px=1.0,
            dwell_s=0.3,
            timeout_s=1.0,
        ),
    ]
    m = PhaseMachine(phases, S)
    p = np.zeros(3)
    g = m.step(0.0, p, {"left": np.array([280.0, 100]), "right": np.array([330.0, 90])}, HOLE)
    assert m.phase.name == "approach"
    at = {k: g.y_star[k].copy() for k in g.y_star}
    for k in range(12):  # sit on the approach target
        g = m.step(0.05 * (k + 1), p, at, HOLE)
    assert m.phase.name == "alignment"
    np.testing.assert_allclose(g.y_star["left"], [300, 320])
    for k in range(30):  # never reach it: timeout after 1 s
        m.step(0.6 + 0.05 * k, p, at, HOLE)
    assert m.failed and "timed out" in m.failed


def test_insertion_descends_with_alignment_rows_and_ends_at_depth():
    settings = ControllerSettings(insertion_depth_m=0.02, insertion_speed_m_s=0.01)
    phases = [
        spec("insertion", "insertion", "|u_peg - u_hole| < 3"),
        spec("release", "release", None),
    ]
    m = PhaseMachine(phases, settings)
    y = {"left": np.array([301.0, 300.0]), "right": np.array([339.0, 300.0])}
    p = np.array([0.0, 0.0, 0.10])
    g = m.step(0.0, p, y, HOLE)
    np.testing.assert_allclose(g.feedforward_m_s, [0, 0, -0.01])
    assert g.A.shape[0] == 4 and g.mask["left"][1] == 0.0
    np.testing.assert_allclose(g.y_star["left"], [300.0, 300.0])
    t = 0.0
    while m.phase.kind == "insertion" and t < 5:
        t += 0.1
        p = p + np.array([0, 0, -0.001])
        m.step(t, p, y, HOLE)
    assert m.phase.kind == "release"
    assert t == pytest.approx(2.0, abs=0.15)
    m.step(t + 0.1, p, y, HOLE)
    assert m.finished


def test_stereo_consistent_targets_reproject_one_point():
    from qpservo.model.camera import look_at, project

    cams = {
        "left": look_at(np.array([-0.8, 0.2, 0.6]), np.zeros(3)).M,
        "right": look_at(np.array([-0.8, -0.2, 0.6]), np.zeros(3)).M,
    }
    hole = {k: project(M, np.zeros(3)) for k, M in cams.items()}
    m = PhaseMachine(
        [spec("alignment", "alignment", "u_peg = u_hole and v_peg = v_hole - hover")],
        ControllerSettings(consistent_targets=True),
    )
    g = m.step(0.0, np.zeros(3), hole, hole, cams)
    from qpservo.model.camera import triangulate

    X = triangulate(cams, g.y_star)
    for k, M in cams.items():
        np.testing.assert_allclose(project(M, X), g.y_star[k], atol=1e-6)


def test_from_task_with_the_cylinder_task_templates():
    from pathlib import Path

    from qpservo.task.spec import Task

    task = Task.from_yaml(Path(__file__).resolve().parents[2] / "tasks" / "cylinder.yaml")
    compiled = {
        ph.name: relations.compile(ph.relation or ph.template, task.params)
        if (ph.relation or ph.template)
        else None
        for ph in task.phases
    }
    m = PhaseMachine.from_task(task, compiled)
    assert [p.kind for p in m.phases] == ["approach", "alignment", "insertion", "release"]
    peg = {"left": np.array([280.0, 100.0]), "right": np.array([330.0, 95.0])}
    g = m.step(0.0, np.zeros(3), peg, HOLE)
    # approach: nearest point of its region to the alignment target, margin inside
    lat, delta = task.params["lateral"], task.params["delta"]
    for s in ("left", "right"):
        assert abs(g.y_star[s][0] - HOLE[s][0]) <= lat - task.controller.target_margin_px + 1e-6
        assert g.y_star[s][1] <= HOLE[s][1] - delta - task.controller.target_margin_px + 1e-6


def test_rows_about_the_hole_only_are_checks():
    ok = spec("a", "approach", "v_peg < v_hole - 100 and u_hole > 10")
    t = region_target(ok, np.array([300, 400, 340, 400.0]), HOLE, margin_px=0.0)
    assert t[1] <= HOLE["left"][1] - 100 + 1e-6
    bad = spec("a", "approach", "v_peg < v_hole - 100 and u_hole < 10")
    with pytest.raises(PhaseError, match="only the hole"):
        region_target(bad, np.zeros(4), HOLE, margin_px=0.0)


@pytest.mark.parametrize("below_rim", ["axis", "servo_u"])
def test_insertion_stops_servoing_u_below_the_rim_unless_told(below_rim):
    settings = ControllerSettings(insertion_depth_m=0.05, insertion_below_rim=below_rim)
    m = PhaseMachine([spec("insertion", "insertion", "|u_peg - u_hole| < 3")], settings)
    p = np.array([0.0, 0.0, 0.10])
    above = {"left": np.array([301.0, 330.0]), "right": np.array([339.0, 325.0])}
    below = {"left": np.array([301.0, 352.0]), "right": np.array([339.0, 346.0])}
    g = m.step(0.0, p, above, HOLE)
    assert g.mask["left"][0] == 1.0 and g.mask["right"][0] == 1.0  # above the rim: servo u
    assert not g.hold_yaw  # the yaw is servoed while the bottom edges are in sight
    m.step(0.1, p - [0, 0, 0.001], below, HOLE)  # the peg point's image reaches the rim
    g = m.step(0.2, p - [0, 0, 0.002], below, HOLE)
    assert g.hold_yaw  # below the rim the yaw is held, whatever the mode
    expected = 0.0 if below_rim == "axis" else 1.0
    assert g.mask["left"][0] == expected and g.mask["right"][0] == expected
    np.testing.assert_allclose(g.feedforward_m_s, [0, 0, -settings.insertion_speed_m_s])


def test_insertion_freezes_u_near_the_rim_and_keeps_the_descent_image_neutral():
    settings = ControllerSettings(insertion_depth_m=0.05, insertion_u_freeze_px=10.0)
    m = PhaseMachine([spec("insertion", "insertion", "|u_peg - u_hole| < 3")], settings)
    p = np.array([0.0, 0.0, 0.10])
    v_hole = {k: float(HOLE[k][1]) for k in HOLE}

    def at(dv_left, dv_right):  # the peg point this many px above the hole point
        return {
            "left": np.array([301.0, v_hole["left"] - dv_left]),
            "right": np.array([339.0, v_hole["right"] - dv_right]),
        }

    g = m.step(0.0, p, at(30.0, 30.0), HOLE)
    assert g.mask["left"][0] == 1.0 and g.neutral is None  # far above: servo u
    g = m.step(0.1, p, at(8.0, 12.0), HOLE)  # within 10 px in one view only
    assert g.mask["left"][0] == 1.0 and g.neutral is None
    g = m.step(0.2, p, at(8.0, 9.0), HOLE)  # within 10 px in both: u frozen
    assert g.mask["left"][0] == 0.0 and g.mask["right"][0] == 0.0
    assert g.neutral["left"][0] == 1.0 and g.neutral["right"][0] == 1.0
    assert g.hold_yaw  # within the yaw band (12 px) too
    g = m.step(0.3, p, at(11.0, 11.0), HOLE)  # a flicker back above does not unfreeze
    assert g.mask["left"][0] == 0.0 and g.neutral is not None
    m.step(0.4, p - [0, 0, 0.001], at(-1.0, -1.0), HOLE)  # the rim
    g = m.step(0.5, p - [0, 0, 0.002], at(-2.0, -2.0), HOLE)
    assert g.neutral is None and g.mask["left"][0] == 0.0  # below it: the axis itself


def test_insertion_holds_the_yaw_from_its_band_above_the_rim():
    settings = ControllerSettings(insertion_depth_m=0.05, insertion_yaw_hold_px=12.0)
    m = PhaseMachine([spec("insertion", "insertion", "|u_peg - u_hole| < 3")], settings)
    p = np.array([0.0, 0.0, 0.10])

    def at(dv_left, dv_right):  # the peg point this many px above the hole point
        return {
            "left": np.array([301.0, HOLE["left"][1] - dv_left]),
            "right": np.array([339.0, HOLE["right"][1] - dv_right]),
        }

    assert not m.step(0.0, p, at(30.0, 30.0), HOLE).hold_yaw
    assert not m.step(0.1, p, at(10.0, 14.0), HOLE).hold_yaw  # one view only
    g = m.step(0.2, p, at(11.0, 11.5), HOLE)
    assert g.hold_yaw and g.mask["left"][0] == 1.0  # the yaw held, u still servoed
    assert m.step(0.3, p, at(13.0, 13.0), HOLE).hold_yaw  # latched
    off = PhaseMachine(
        [spec("insertion", "insertion", "|u_peg - u_hole| < 3")],
        ControllerSettings(insertion_depth_m=0.05, insertion_yaw_hold_px=0.0),
    )
    assert not off.step(0.0, p, at(5.0, 5.0), HOLE).hold_yaw  # 0: servoed down to the rim
