"""Where things are in the compiled MuJoCo model: joint addresses, actuators, bodies, sites,
cameras and the geoms of each object (read once after compiling)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from relations.names import VIEWS
from sim import scene as sc


@dataclass(frozen=True)
class SceneIds:
    qadr: np.ndarray  # (6,) qpos addresses of the arm's joints
    vadr: np.ndarray  # (6,) qvel addresses
    act_pos: np.ndarray  # (6,) position servo actuators
    act_vel: np.ndarray  # (6,) velocity servo actuators
    act_fingers: np.ndarray  # (2,) finger actuators
    peg_body: int
    gripper_body: int
    tool_body: int
    fixture_body: int
    peg_free_q: int  # qpos address of the peg's free joint
    peg_free_v: int  # qvel address
    peg_site: int  # the true peg point (bottom-face centre)
    tcp_site: int  # the nominal peg point on the tool
    hole_site: int  # the hole's top-opening centre
    weld: int  # the grasp's weld equality
    marker_body: int
    marker_geom: int
    cam: dict[str, int]
    peg_geoms: frozenset[int]
    fixture_geoms: frozenset[int]
    red_geoms: frozenset[int]  # the fixture's red walls (what "hole" segments)
    is_peg: np.ndarray  # (ngeom,) bool
    is_fix: np.ndarray  # (ngeom,) bool

    @classmethod
    def of(cls, m: mujoco.MjModel) -> SceneIds:
        peg_body, fixture_body = m.body("peg").id, m.body("fixture").id
        peg_geoms = frozenset(i for i in range(m.ngeom) if m.geom_bodyid[i] == peg_body)
        fixture_geoms = frozenset(i for i in range(m.ngeom) if m.geom_bodyid[i] == fixture_body)
        is_peg = np.zeros(m.ngeom, bool)
        is_peg[list(peg_geoms)] = True
        is_fix = np.zeros(m.ngeom, bool)
        is_fix[list(fixture_geoms)] = True
        return cls(
            qadr=np.array([m.jnt_qposadr[m.joint(j).id] for j in sc.JOINTS]),
            vadr=np.array([m.jnt_dofadr[m.joint(j).id] for j in sc.JOINTS]),
            act_pos=np.array([m.actuator(f"{j}_pos").id for j in sc.JOINTS]),
            act_vel=np.array([m.actuator(f"{j}_vel").id for j in sc.JOINTS]),
            act_fingers=np.array([m.actuator(f"finger_{s}").id for s in VIEWS]),
            peg_body=peg_body,
            gripper_body=m.body("gripper").id,
            tool_body=m.body("tool0").id,
            fixture_body=fixture_body,
            peg_free_q=int(m.jnt_qposadr[m.joint("peg_free").id]),
            peg_free_v=int(m.jnt_dofadr[m.joint("peg_free").id]),
            peg_site=m.site("peg_point").id,
            tcp_site=m.site("peg_point_nominal").id,
            hole_site=m.site("hole_point").id,
            weld=m.equality("grasp").id,
            marker_body=m.body("marker").id,
            marker_geom=m.geom("marker_geom").id,
            cam={s: m.camera(s).id for s in VIEWS},
            peg_geoms=peg_geoms,
            fixture_geoms=fixture_geoms,
            red_geoms=frozenset(
                i for i in fixture_geoms if m.geom(i).name.startswith("fixture_wall")
            ),
            is_peg=is_peg,
            is_fix=is_fix,
        )
