"""The scene builder's fixture: convex walls whose inner faces form the hole exactly."""

import math

import mujoco
import numpy as np
import pytest

from qpservo.task.spec import Task
from sim.scene import inradius
from sim.world import open_world


@pytest.mark.parametrize("name,sides", [("cylinder", 24), ("square", 4), ("hexagon", 6)])
def test_fixture_walls_form_the_hole(name, sides):
    task = Task.from_yaml(f"tasks/{name}.yaml")
    w = open_world(task, trial=1, randomize=False)
    m, d = w.model, w.data
    hole = d.site_xpos[w.ids.hole_site]
    walls = [i for i in range(m.ngeom) if m.geom(i).name.startswith("fixture_wall_")]
    assert len(walls) == sides
    a = inradius(task.hole.shape, task.hole.size_m)
    for g in walls:
        assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX  # convex pieces
        R = d.geom_xmat[g].reshape(3, 3)
        normal = R[:, 0]  # box x axis points away from the axis
        centre = d.geom_xpos[g] - hole
        inner = float(normal[:2] @ centre[:2]) - m.geom_size[g][0]
        assert inner == pytest.approx(a, abs=1e-12)
        top = d.geom_xpos[g][2] + m.geom_size[g][2]
        assert top == pytest.approx(hole[2], abs=1e-12)
    floor = m.geom("fixture_floor").id
    floor_top = d.geom_xpos[floor][2] + m.geom_size[floor][2]
    depth = hole[2] - floor_top
    assert depth == pytest.approx(task.hole.length_m) and depth >= 0.040
    # the peg fits with the clearance of the paper's pairs (45 vs 40 mm)
    assert 0.002 <= w.clearance_m <= 0.005
    if name != "cylinder":
        # square / hexagon faces of the hole are parallel to the peg's faces at the start
        yaw = w.hole_yaw
        peg_x = d.xmat[w.ids.peg_body].reshape(3, 3)[:, 0]
        assert abs(math.sin(sides / 2 * (math.atan2(peg_x[1], peg_x[0]) - yaw))) < 1e-3
    np.testing.assert_allclose(hole[:2], task.scene.trials[0].hole_xy_m, atol=1e-12)
