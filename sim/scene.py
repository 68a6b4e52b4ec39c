"""Scene builder: the UR3e URDF imported with MjSpec, plus table, gripper, peg, fixture,
cameras, lights and actuators around it.

The robot's kinematics come only from ``sim/assets/ur3e.urdf`` (the same file Pinocchio
reads); this module adds what a URDF does not describe. Everything is in the robot's base
frame, z up, the table top at z = 0.

Collision bits (contype / conaffinity): table and fixture 1/0, peg 2/1, gripper fingers
4/1. So the peg touches table and fixture, the fingers touch table and fixture but not
the peg (the grasp is a weld), and the arm links are visual only.

Geom groups: 0 collision+visual, 1 visual only, 3 hidden (never rendered).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

URDF_PATH = Path(__file__).resolve().parent / "assets" / "ur3e.urdf"
JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
ROBOT_BODIES = (
    "base_link",
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
    "tool0",
)
# neutral greys only: perception keys on red (fixture) and green (peg)
GREY_ROBOT = (0.62, 0.64, 0.66, 1.0)
GREY_DARK = (0.28, 0.29, 0.31, 1.0)
GREY_GRIPPER = (0.40, 0.41, 0.43, 1.0)
TABLE_RGBA = (0.72, 0.72, 0.71, 1.0)
HOLE_INNER_RGBA = (0.16, 0.16, 0.17, 1.0)  # inner walls and bottom: dark, not red
TRIPOD_RGBA = (0.22, 0.22, 0.23, 1.0)

# gripper geometry in the tool0 frame (z out of the flange) [m]
PALM_LEN = 0.040  # palm from the flange face to its bottom
PEG_TOP = 0.045  # the peg's top face (a 5 mm gap below the palm)
FINGER_LEN = 0.035
FINGER_T = 0.008  # finger thickness (along the opening direction)
FINGER_OPEN = 0.020  # extra opening of each finger when released
# peg/fixture/table contacts: stiff (timeconst 4 ms, impedance 0.99-0.999), so a peg pushed by
# the stiff arm onto the rim stops there instead of sinking through the wall (MuJoCo's
# default 20 ms contacts are softer than the 4 ms grasp weld)
CONTACT_SOLREF = (0.004, 1.0)
CONTACT_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)
# the hole's wall boxes act 0.15 mm before touching (MuJoCo geom margin, no gap): a peg whose
# side reaches the geometric bore must push the held peg 0.15 mm sideways to go in, which the
# arm and grasp (~120-150 N/mm laterally) resist with >= 20 N; a peg 0.2 mm inside the bore
# feels nothing (tests/sim/test_rim_contact.py). The bore is effectively 0.15 mm narrower.
RIM_MARGIN_M = 0.00015
# gains of the joint servos (our choice: stiff enough that the tool follows the reference
# to ~0.1 mm; the UR's own servo gains are not published)
KP = (8000.0, 8000.0, 5000.0, 1500.0, 1500.0, 1500.0)  # [N m / rad]
ARMATURE = (0.05, 0.05, 0.05, 0.02, 0.02, 0.02)  # reflected rotor inertia estimate [kg m^2]


@dataclass(frozen=True)
class CameraPose:
    name: str
    pos: np.ndarray  # (3,) [m]
    xmat: np.ndarray  # (3, 3) columns = camera x (right), y (up), z (backwards), MuJoCo's


@dataclass(frozen=True)
class Light:
    direction: np.ndarray  # (3,)
    intensity: float
    castshadow: bool


@dataclass(frozen=True)
class Layout:
    """The configuration the model is compiled with; ``World.reset`` then moves the fixture,
    cameras and lights (model fields) for each episode's seeded draws."""

    hole_pos: np.ndarray  # (3,) fixture origin on the table [m]
    hole_yaw: float  # [rad]
    q0: np.ndarray  # (6,) [rad]
    cameras: tuple[CameraPose, ...]
    lights: tuple[Light, ...]


@dataclass(frozen=True)
class PegGeometry:
    shape: str
    size: float  # diameter (cylinder) or side (square, hexagon) [m]
    length: float  # [m]
    half_x: float  # half extent along the gripper's opening direction [m]


def polygon_sides(shape: str, segments: int) -> int:
    return {"cylinder": segments, "square": 4, "hexagon": 6}[shape]


def inradius(shape: str, size: float) -> float:
    """Distance from the axis to a flat side [m] (for the cylinder: its radius)."""
    if shape == "cylinder":
        return size / 2
    if shape == "square":
        return size / 2
    if shape == "hexagon":
        return size * math.sqrt(3) / 2
    raise ValueError(f"unknown shape {shape!r}: use cylinder, square or hexagon")


def look_at(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera rotation (columns x right, y up, z backwards), upright: x stays horizontal."""
    f = target - pos
    f = f / np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    if np.linalg.norm(r) < 1e-9:
        raise ValueError("a camera cannot look straight down with no roll defined")
    r = r / np.linalg.norm(r)
    u = np.cross(r, f)
    return np.column_stack([r, u, -f])


def mat2quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
    return q


def yaw_quat(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def peg_geometry(shape: str, size: float, length: float) -> PegGeometry:
    half_x = {"cylinder": size / 2, "square": size / 2, "hexagon": size * math.sqrt(3) / 2}[shape]
    return PegGeometry(shape, size, length, half_x)


def build_spec(task, layout: Layout, *, image_size: tuple[int, int]) -> tuple[mujoco.MjSpec, dict]:
    """The whole world as an MjSpec (compile with ``spec.compile()``) and the fixture's
    dimensions (``top``: hole rim height above the table, ``inradius``, ``sides``)."""
    from sim.bodies import add_fixture, add_gripper  # they build on this module's constants

    scene = task.scene
    spec = mujoco.MjSpec.from_file(str(URDF_PATH))
    _set_options(spec, task, image_size)
    set_up_arm(spec)
    peg = peg_geometry(task.peg.shape, task.peg.size_m, task.peg.length_m)
    add_gripper(spec, spec.body("tool0"), peg)
    _add_table(spec, scene)
    info = add_fixture(spec, task, scene, layout)
    _add_peg(spec, task, peg)
    _add_lights(spec, scene, layout)
    _add_cameras(spec, task, layout)
    _add_marker(spec)
    _add_overview(spec, scene)
    return spec, info


def _set_options(spec: mujoco.MjSpec, task, image_size: tuple[int, int]) -> None:
    """Physics (timestep, integrator, friction cone) and rendering options."""
    scene = task.scene
    spec.modelname = f"qpservo_{task.name}"
    spec.option.timestep = 1.0 / scene.physics_hz
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 5.0
    spec.visual.global_.offwidth = max(image_size[0], 800)
    spec.visual.global_.offheight = max(image_size[1], 600)
    spec.visual.headlight.ambient = [scene.ambient] * 3
    spec.visual.headlight.diffuse = [0.15] * 3
    spec.visual.headlight.specular = [0.0] * 3
    spec.visual.quality.shadowsize = 2048
    spec.visual.quality.offsamples = scene.render_samples
    spec.visual.map.znear = 0.02
    spec.stat.extent = 1.0
    spec.stat.center = list(scene.look_at_m)


def set_up_arm(spec: mujoco.MjSpec) -> None:
    """The URDF arm: grey visuals, inert collision copies, gravity compensation, and a
    position and a velocity servo per joint."""
    # the arm: visual geoms grey, collision copies hidden and inert (links do not collide)
    for gi, g in enumerate(spec.geoms):
        g.contype = g.conaffinity = 0
        if g.group == 1:
            g.rgba = list(GREY_DARK if gi % 4 == 0 else GREY_ROBOT)
        else:
            g.group = 3
    for name in ROBOT_BODIES:
        spec.body(name).gravcomp = 1.0  # the UR controller compensates gravity
    for jname, kp, arm in zip(JOINTS, KP, ARMATURE, strict=True):
        spec.joint(jname).armature = arm
        pos = spec.add_actuator()
        pos.name = f"{jname}_pos"
        pos.target = jname
        pos.trntype = mujoco.mjtTrn.mjTRN_JOINT
        pos.set_to_position(kp=kp)
        vel = spec.add_actuator()
        vel.name = f"{jname}_vel"
        vel.target = jname
        vel.trntype = mujoco.mjtTrn.mjTRN_JOINT
        vel.set_to_velocity(kv=1.0)  # real gain set after compile (needs the mass matrix)


def _add_table(spec: mujoco.MjSpec, scene) -> None:
    table = spec.worldbody.add_geom()
    table.name = "table"
    table.type = mujoco.mjtGeom.mjGEOM_PLANE
    table.size = [4.0, 4.0, 0.05]
    table.rgba = list(TABLE_RGBA)
    table.contype, table.conaffinity = 1, 0
    table.friction = [scene.friction, 0.005, 0.0001]
    table.solref, table.solimp = list(CONTACT_SOLREF), list(CONTACT_SOLIMP)


def _add_peg(spec: mujoco.MjSpec, task, peg: PegGeometry) -> None:
    """The peg as a free body with its bottom-face site, welded to the gripper."""
    from sim.bodies import add_peg_geom

    scene = task.scene
    pb = spec.worldbody.add_body()
    pb.name = "peg"
    pb.add_freejoint().name = "peg_free"
    add_peg_geom(spec, pb, peg, task.peg.rgba, scene.peg_density_kg_m3, scene.friction)
    ps = pb.add_site()
    ps.name = "peg_point"
    ps.pos = [0, 0, peg.length / 2]  # peg frame z points from its top to its bottom face
    ps.size = [0.002, 0, 0]
    ps.group = 3

    weld = spec.add_equality()
    weld.name = "grasp"
    weld.type = mujoco.mjtEq.mjEQ_WELD
    weld.objtype = mujoco.mjtObj.mjOBJ_BODY
    weld.name1 = "gripper"
    weld.name2 = "peg"
    weld.solref = [0.004, 1.0]
    weld.solimp = [0.95, 0.99, 0.001, 0.5, 2]
    weld.active = 1


def _add_lights(spec: mujoco.MjSpec, scene, layout: Layout) -> None:
    for k, light in enumerate(layout.lights):
        L = spec.worldbody.add_light()
        L.name = f"light_{k}"
        L.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
        d = light.direction / np.linalg.norm(light.direction)
        L.dir = list(d)
        L.pos = list(np.array(scene.look_at_m) - 1.5 * d)
        L.diffuse = [light.intensity] * 3
        L.specular = [0.1] * 3
        L.ambient = [0.0] * 3
        L.castshadow = bool(light.castshadow)


def _add_cameras(spec: mujoco.MjSpec, task, layout: Layout) -> None:
    """The stereo cameras, each on a tripod."""
    from sim.bodies import add_tripod

    fovy = task.scene.camera.fovy_deg
    for cam in layout.cameras:
        c = spec.worldbody.add_camera()
        c.name = cam.name
        c.pos = list(cam.pos)
        c.quat = list(mat2quat(cam.xmat))
        c.fovy = fovy
        add_tripod(spec, cam)


def _add_marker(spec: mujoco.MjSpec) -> None:
    # a marker for projection tests (mocap, parked under the table until World.set_marker)
    mk = spec.worldbody.add_body()
    mk.name = "marker"
    mk.mocap = True
    mk.pos = [0, 0, -10.0]
    mg = mk.add_geom()
    mg.name = "marker_geom"
    mg.type = mujoco.mjtGeom.mjGEOM_SPHERE
    mg.size = [0.005, 0, 0]
    mg.rgba = [0.2, 0.3, 0.9, 1.0]
    mg.contype = mg.conaffinity = 0
    mg.group = 2
    mg.castshadow = False


def _add_overview(spec: mujoco.MjSpec, scene) -> None:
    # a third-person view for people (not used by the controller)
    look = np.array(scene.look_at_m)
    over_pos = look + np.array([0.95, -0.85, 0.60])
    ov = spec.worldbody.add_camera()
    ov.name = "overview"
    ov.pos = list(over_pos)
    ov.quat = list(mat2quat(look_at(over_pos, look + np.array([-0.12, -0.02, 0.02]))))
    ov.fovy = 42.0
