"""Scene of the eye-in-hand task: the UR3e (from ``sim/assets/ur3e.urdf``) with a wrist
camera, over a painted car-body panel holding a refuelling port.

The port: a brushed-steel ring (specular, shiny, reflective) whose flat top face is the
region O the servo uses, around a dark, recessed opening lined in black, and (keyed
variant) the flap's steel hinge block beside the ring. Geometry comes from the task's
``PortSpec``, so the controller's region and the rendered one are the same shape.

The wrist camera is a MuJoCo camera on the URDF's ``wrist_camera_optical`` body (OpenCV
axes; MuJoCo cameras look along -z with y up, hence the half turn about x).

Geom groups as sim.scene: 0 collision+visual, 1 visual only, 3 hidden.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from sim.scene import GREY_DARK, URDF_PATH, set_up_arm

STEEL_RGBA = (0.52, 0.53, 0.55, 1.0)
OPENING_RGBA = (0.03, 0.03, 0.035, 1.0)
RING_HEIGHT = 0.004  # the ring stands this proud of the panel [m]
OPENING_DEPTH = 0.0035  # the dark opening's floor below the ring's top face [m]
FLOOR_RGBA = (0.55, 0.56, 0.57, 1.0)
PORT_TOP_GEOMS = ("port_ring_top", "port_hinge")


def _annulus_mesh(spec, name: str, r_out: float, r_in: float, z0: float, z1: float, *, n=128):
    """A ring prism: flat top face at z1, outer wall down to z0 (no bottom, no inner wall:
    the opening's dark lining is a separate geom). Visual-only (non-convex)."""
    a = 2 * math.pi * np.arange(n) / n
    c, s = np.cos(a), np.sin(a)
    verts = np.vstack(
        [
            np.c_[r_out * c, r_out * s, np.full(n, z1)],  # 0..n-1 outer top
            np.c_[r_in * c, r_in * s, np.full(n, z1)],  # n..2n-1 inner top
            np.c_[r_out * c, r_out * s, np.full(n, z0)],  # 2n.. outer bottom
        ]
    )
    faces = []
    for k in range(n):
        j = (k + 1) % n
        faces += [[k, j, n + j], [k, n + j, n + k]]  # top, counter-clockwise seen from +z
        faces += [[2 * n + k, 2 * n + j, j], [2 * n + k, j, k]]  # outer wall, facing out
    mesh = spec.add_mesh()
    mesh.name = name
    mesh.uservert = verts.ravel().tolist()
    mesh.userface = np.asarray(faces).ravel().tolist()


def _tube_mesh(spec, name: str, r: float, z0: float, z1: float, *, n=128):
    """An open cylinder's wall (normals inwards), the opening's lining."""
    a = 2 * math.pi * np.arange(n) / n
    verts = np.vstack([np.c_[r * np.cos(a), r * np.sin(a), np.full(n, z)] for z in (z0, z1)])
    faces = []
    for k in range(n):
        j = (k + 1) % n
        faces += [[k, n + k, n + j], [k, n + j, j]]
    mesh = spec.add_mesh()
    mesh.name = name
    mesh.uservert = verts.ravel().tolist()
    mesh.userface = np.asarray(faces).ravel().tolist()


def _materials(spec, task) -> None:
    steel = spec.add_material()
    steel.name = "brushed_steel"
    steel.rgba = list(STEEL_RGBA)
    steel.specular = 0.9
    steel.shininess = 0.55
    steel.reflectance = 0.25
    paint = spec.add_material()
    paint.name = "car_paint"
    paint.rgba = list(task.scene.panel.rgba)
    paint.specular = 0.25
    paint.shininess = 0.3
    black = spec.add_material()
    black.name = "opening"
    black.rgba = list(OPENING_RGBA)
    black.specular = 0.05


def _visual(body, name: str, **kw) -> mujoco.MjsGeom:
    g = body.add_geom()
    g.name = name
    g.contype = g.conaffinity = 0
    g.group = 1
    g.castshadow = False
    for k, v in kw.items():
        setattr(g, k, v)
    return g


def _add_port(spec, task) -> None:
    """The port body (moved per episode by PortWorld.reset): origin at the ring's top-face
    centre, z along the port's axis."""
    p = task.port
    body = spec.worldbody.add_body()
    body.name = "port"
    body.mocap = True  # placed per episode; static
    _annulus_mesh(spec, "ring_mesh", p.ring_outer_radius_m, p.ring_inner_radius_m, -RING_HEIGHT, 0)
    _visual(body, "port_ring_top", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="ring_mesh")
    body.geoms[-1].material = "brushed_steel"
    _tube_mesh(spec, "lining_mesh", p.ring_inner_radius_m, -OPENING_DEPTH, 0.0)
    _visual(body, "port_lining", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="lining_mesh")
    body.geoms[-1].material = "opening"
    _visual(
        body,
        "port_opening",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[p.ring_inner_radius_m + 1e-4, 1e-4, 0],
        pos=[0, 0, -OPENING_DEPTH],
    )
    body.geoms[-1].material = "opening"
    if p.keyed:
        x0, x1, w = p.hinge_inner_m, p.hinge_outer_m, p.hinge_half_width_m
        _visual(
            body,
            "port_hinge",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[(x1 - x0) / 2, w, RING_HEIGHT / 2],
            pos=[(x0 + x1) / 2, 0, -RING_HEIGHT / 2],
        )
        body.geoms[-1].material = "brushed_steel"


def _add_camera(spec, task) -> None:
    cam = task.scene.camera
    optical = spec.body(cam.frame)
    c = optical.add_camera()
    c.name = "wrist"
    c.quat = [0.0, 1.0, 0.0, 0.0]  # OpenCV (z forward, y down) -> MuJoCo (-z forward, y up)
    c.fovy = cam.fovy_deg
    # the camera housing behind the lens (outside its view), on the flange
    _visual(
        optical,
        "wrist_camera_housing",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.045, 0.013, 0.013],
        pos=[0, 0, -0.014],
        rgba=[0.12, 0.12, 0.13, 1.0],
    )
    _visual(
        spec.body("tool0"),
        "wrist_camera_bracket",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.012, 0.03, 0.004],
        pos=[0, -0.03, 0.004],
        rgba=list(GREY_DARK),
    )


def build_port_spec(task, *, image_size: tuple[int, int]) -> mujoco.MjSpec:
    """The eye-in-hand world as an MjSpec (``spec.compile()`` it)."""
    scene = task.scene
    spec = mujoco.MjSpec.from_file(str(URDF_PATH))
    spec.modelname = f"qpservo_{task.name}"
    spec.option.timestep = 1.0 / scene.physics_hz
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.global_.offwidth = max(image_size[0], 800)
    spec.visual.global_.offheight = max(image_size[1], 600)
    spec.visual.headlight.ambient = [scene.ambient] * 3
    spec.visual.headlight.diffuse = [0.1] * 3
    spec.visual.headlight.specular = [0.0] * 3
    spec.visual.quality.offsamples = scene.render_samples
    spec.visual.map.znear = 0.01
    spec.stat.extent = 1.0
    set_up_arm(spec)
    _materials(spec, task)
    _add_camera(spec, task)
    floor = spec.worldbody.add_geom()
    floor.name = "floor"
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [3.0, 3.0, 0.05]
    floor.rgba = list(FLOOR_RGBA)
    floor.contype = floor.conaffinity = 0
    pn = scene.panel
    half = [pn.size_m[0] / 2, pn.size_m[1] / 2, pn.top_z_m / 2]
    g = spec.worldbody.add_geom()
    g.name = "panel"
    g.type = mujoco.mjtGeom.mjGEOM_BOX
    g.size = half
    g.pos = [pn.centre_xy_m[0], pn.centre_xy_m[1], pn.top_z_m / 2]
    g.material = "car_paint"
    g.contype = g.conaffinity = 0
    _add_port(spec, task)
    look = np.array([pn.centre_xy_m[0], pn.centre_xy_m[1], pn.top_z_m])
    for k, light in enumerate(scene.lights):
        L = spec.worldbody.add_light()
        L.name = f"light_{k}"
        L.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
        d = np.asarray(light.direction, float)
        d = d / np.linalg.norm(d)
        L.dir = list(d)
        L.pos = list(look - 1.5 * d)
        L.diffuse = [light.intensity] * 3
        L.specular = [0.35] * 3
        L.castshadow = bool(light.castshadow)
    ov = spec.worldbody.add_camera()
    ov.name = "overview"
    eye = look + np.array([0.55, -0.45, 0.45])
    from sim.scene import look_at

    ov.pos = list(eye)
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(look_at(eye, look + [-0.05, 0.1, 0.1])).ravel())
    ov.quat = list(q)
    ov.fovy = 45.0
    return spec
