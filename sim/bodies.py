"""The scene's bodies beside the arm: the parallel gripper, the peg's geometry, the hole
fixture (red top, dark lining, convex wall pieces), the camera tripods."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from sim.scene import (
    CONTACT_SOLIMP,
    CONTACT_SOLREF,
    FINGER_LEN,
    FINGER_OPEN,
    FINGER_T,
    GREY_DARK,
    GREY_GRIPPER,
    HOLE_INNER_RGBA,
    PALM_LEN,
    PEG_TOP,
    RIM_MARGIN_M,
    TRIPOD_RGBA,
    CameraPose,
    Layout,
    PegGeometry,
    inradius,
    mat2quat,
    polygon_sides,
    yaw_quat,
)


def hexagon_mesh(spec: mujoco.MjSpec, name: str, circumradius: float, half_len: float) -> None:
    """Hexagonal prism, vertices at 30 + 60k deg (flats face +-x), axis z."""
    verts = []
    for z in (-half_len, half_len):
        for k in range(6):
            a = math.radians(30 + 60 * k)
            verts += [circumradius * math.cos(a), circumradius * math.sin(a), z]
    mesh = spec.add_mesh()
    mesh.name = name
    mesh.uservert = verts  # convex: MuJoCo's hull is exactly the prism


def add_peg_geom(spec, body, peg: PegGeometry, rgba, density: float, friction: float) -> None:
    g = body.add_geom()
    g.name = "peg_geom"
    if peg.shape == "cylinder":
        g.type = mujoco.mjtGeom.mjGEOM_CYLINDER
        g.size = [peg.size / 2, peg.length / 2, 0]
    elif peg.shape == "square":
        g.type = mujoco.mjtGeom.mjGEOM_BOX
        g.size = [peg.size / 2, peg.size / 2, peg.length / 2]
    else:
        hexagon_mesh(spec, "peg_hexagon", peg.size, peg.length / 2)
        g.type = mujoco.mjtGeom.mjGEOM_MESH
        g.meshname = "peg_hexagon"
    g.rgba = list(rgba)
    g.castshadow = False
    g.density = density
    g.contype, g.conaffinity = 2, 1
    g.friction = [friction, 0.005, 0.0001]
    g.solref, g.solimp = list(CONTACT_SOLREF), list(CONTACT_SOLIMP)
    g.condim = 3


def add_fixture(spec, task, scene, layout: Layout) -> dict:
    """Red fixture with a prismatic hole, built from convex boxes: N wall boxes whose inner
    faces form a regular N-gon of the hole's inradius, and a floor. The walls' inner faces
    and the floor are lined with a dark visual layer, so only the top and outer walls are red.
    """
    hole = task.hole
    n = polygon_sides(hole.shape, scene.cylinder_segments)
    a = inradius(hole.shape, hole.size_m)
    floor = scene.fixture_floor_m
    depth = hole.length_m
    top = floor + depth
    body = spec.worldbody.add_body()
    body.name = "fixture"
    body.pos = list(layout.hole_pos)
    body.quat = yaw_quat(layout.hole_yaw)
    half_tan = math.tan(math.pi / n)
    for k in range(n):
        phi = 2 * math.pi * k / n  # wall normal (square/hexagon flats face +-x at yaw 0)
        _fixture_wall(body, k, phi, inradius_m=a, top_m=top, half_tan=half_tan, hole=hole,
                      scene=scene)  # fmt: skip
        _fixture_lining(body, k, phi, inradius_m=a, floor_m=floor, top_m=top, half_tan=half_tan)
    f = body.add_geom()
    f.name = "fixture_floor"
    f.type = mujoco.mjtGeom.mjGEOM_BOX
    f.size = [a + 0.002, a + 0.002, floor / 2]
    f.pos = [0, 0, floor / 2]
    f.rgba = list(HOLE_INNER_RGBA)
    f.castshadow = False
    f.contype, f.conaffinity = 1, 0
    f.friction = [scene.friction, 0.005, 0.0001]
    f.solref, f.solimp = list(CONTACT_SOLREF), list(CONTACT_SOLIMP)
    site = body.add_site()
    site.name = "hole_point"
    site.pos = [0, 0, top]
    site.size = [0.002, 0, 0]
    site.group = 3
    return {"top": top, "inradius": a, "sides": n}


def _fixture_wall(body, k: int, phi: float, *, inradius_m, top_m, half_tan, hole, scene):
    """Wall box k of the fixture, its inner face at the hole's inradius, normal at phi [rad]."""
    t = scene.fixture_wall_m
    c, s = math.cos(phi), math.sin(phi)
    w = body.add_geom()
    w.name = f"fixture_wall_{k}"
    w.type = mujoco.mjtGeom.mjGEOM_BOX
    w.size = [t / 2, (inradius_m + t) * half_tan, top_m / 2]
    w.pos = [(inradius_m + t / 2) * c, (inradius_m + t / 2) * s, top_m / 2]
    w.quat = yaw_quat(phi)
    w.rgba = list(hole.rgba)
    w.castshadow = False  # avoids shadow acne on the red faces (perception keys on them)
    w.contype, w.conaffinity = 1, 0
    w.friction = [scene.friction, 0.005, 0.0001]
    w.solref, w.solimp = list(CONTACT_SOLREF), list(CONTACT_SOLIMP)
    w.margin = RIM_MARGIN_M  # see sim.scene.RIM_MARGIN_M


LINING_T_M, LINING_PROTRUDE_M, LINING_GAP_M = 0.001, 0.0003, 0.0002


def _fixture_lining(body, k: int, phi: float, *, inradius_m, floor_m, top_m, half_tan):
    """The dark visual layer on wall k's inner face (no contact), so the opening's inside is
    not red."""
    c, s = math.cos(phi), math.sin(phi)
    lin = body.add_geom()
    lin.name = f"fixture_lining_{k}"
    lin.type = mujoco.mjtGeom.mjGEOM_BOX
    zlo, zhi = floor_m, top_m - LINING_GAP_M
    r = inradius_m - LINING_PROTRUDE_M + LINING_T_M / 2
    lin.size = [LINING_T_M / 2, inradius_m * half_tan, (zhi - zlo) / 2]
    lin.pos = [r * c, r * s, (zlo + zhi) / 2]
    lin.quat = yaw_quat(phi)
    lin.rgba = list(HOLE_INNER_RGBA)
    lin.castshadow = False
    lin.contype = lin.conaffinity = 0
    lin.group = 1


def add_gripper(spec, tool0, peg: PegGeometry) -> None:
    g = tool0.add_body()
    g.name = "gripper"
    g.gravcomp = 1.0
    coupling = g.add_geom()
    coupling.name = "gripper_coupling"
    coupling.type = mujoco.mjtGeom.mjGEOM_CYLINDER
    coupling.size = [0.032, 0.006, 0]
    coupling.pos = [0, 0, 0.006]
    coupling.rgba = list(GREY_DARK)
    coupling.mass = 0.1
    coupling.contype = coupling.conaffinity = 0
    palm = g.add_geom()
    palm.name = "gripper_palm"
    palm.type = mujoco.mjtGeom.mjGEOM_BOX
    half_w = peg.half_x + FINGER_T + FINGER_OPEN + 0.006
    palm.size = [half_w, 0.022, (PALM_LEN - 0.012) / 2]
    palm.pos = [0, 0, 0.012 + (PALM_LEN - 0.012) / 2]
    palm.rgba = list(GREY_GRIPPER)
    palm.mass = 0.35
    palm.contype, palm.conaffinity = 4, 1
    for side, sgn in (("left", 1.0), ("right", -1.0)):
        fb = g.add_body()
        fb.name = f"finger_{side}"
        fb.gravcomp = 1.0
        fb.pos = [sgn * (peg.half_x + FINGER_T / 2), 0, PALM_LEN + FINGER_LEN / 2]
        j = fb.add_joint()
        j.name = f"finger_{side}_joint"
        j.type = mujoco.mjtJoint.mjJNT_SLIDE
        j.axis = [sgn, 0, 0]  # + opens
        j.range = [0.0, FINGER_OPEN]
        j.limited = 1
        j.armature = 0.001
        j.damping = [5.0, 0.0, 0.0]
        fg = fb.add_geom()
        fg.name = f"finger_{side}_geom"
        fg.type = mujoco.mjtGeom.mjGEOM_BOX
        fg.size = [FINGER_T / 2, 0.012, FINGER_LEN / 2]
        fg.rgba = list(GREY_GRIPPER)
        fg.mass = 0.04
        fg.contype, fg.conaffinity = 4, 1
        act = spec.add_actuator()
        act.name = f"finger_{side}"
        act.target = j.name
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=200.0, kv=10.0)
        act.ctrlrange = [0.0, FINGER_OPEN]
        act.ctrllimited = 1
    tcp = g.add_site()
    tcp.name = "peg_point_nominal"
    tcp.pos = [0, 0, PEG_TOP + peg.length]
    tcp.size = [0.002, 0, 0]
    tcp.group = 3


def add_tripod(spec, cam: CameraPose) -> None:
    base = spec.worldbody.add_body()
    base.name = f"tripod_{cam.name}"
    head = base.add_geom()
    head.type = mujoco.mjtGeom.mjGEOM_BOX
    head.size = [0.03, 0.025, 0.02]
    head.pos = list(cam.pos + cam.xmat[:, 2] * 0.03)
    head.quat = list(mat2quat(cam.xmat))
    head.rgba = list(TRIPOD_RGBA)
    head.contype = head.conaffinity = 0
    head.group = 1
    apex = cam.pos + cam.xmat[:, 2] * 0.03 - np.array([0.0, 0.0, 0.02])
    for k in range(3):
        a = 2 * math.pi * k / 3 + math.pi / 2
        leg_end = np.array([apex[0], apex[1], 0.0]) + 0.15 * np.array(
            [math.cos(a), math.sin(a), 0.0]
        )
        top = apex
        leg = base.add_geom()
        leg.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        leg.fromto = list(top) + list(leg_end)
        leg.size = [0.006, 0, 0]
        leg.rgba = list(TRIPOD_RGBA)
        leg.contype = leg.conaffinity = 0
        leg.group = 1
