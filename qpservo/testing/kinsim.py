"""Kinematic stereo simulation (no MuJoCo): a point moved by its commanded 3-D velocity, two
random cameras 0.4 m apart, Gaussian pixel noise. Used by the controller tests and by
benchmarks/servo_bench.py.

Scenario per seed: a hole point ``H`` on a table; the peg point starts 10-20 cm above and
beside it. Phase 1 (approach) servos to the point 6 cm above ``H`` while the relation
``v_peg_c <= v_hole_c - delta_c`` (per view, the target 4 px inside the boundary) and
``|u_peg - u_hole| <= lateral`` are kept by the QP; phase 2 (alignment) servos to 2 cm
above ``H``. The controller gets measured pixels and the point's kinematic position only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from qpservo.control import Goal, StereoServo
from qpservo.model.camera import PinholeCamera, look_at, perturbed, project, relative_error
from qpservo.model.point_mass import PointMassModel
from qpservo.settings.controller import ControllerSettings

SIDES = ("left", "right")


@dataclass(frozen=True)
class Scene:
    cams: dict[str, PinholeCamera]
    nominal: dict[str, PinholeCamera]
    hole: np.ndarray  # (3,)
    p0: np.ndarray  # (3,)
    approach: np.ndarray  # (3,) approach target point
    align: np.ndarray  # (3,) alignment target point
    A: np.ndarray  # (m, 8) approach relation rows
    b: np.ndarray  # (m,)


def make_scene(
    seed: int,
    *,
    inside_px: float = 4.0,
    baseline_m: float = 0.4,
    error: tuple[float, float, float] = (0.3, 15.0, 0.1),
) -> Scene:
    rng = np.random.default_rng(seed)
    H = np.array([0.4 + rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0.05])
    cams = _cameras(rng, H, baseline_m)
    fe, rd, tm = error
    nominal = {
        side: perturbed(
            cams[side], seed=seed * 7919 + k, focal_error=fe, rotation_deg=rd, translation_m=tm
        )
        for k, side in enumerate(SIDES)
    }
    approach = H + np.array([0.0, 0.0, 0.06])
    align = H + np.array([0.0, 0.0, 0.02])
    A, b = _approach_rows(cams, H, approach, inside_px)
    for _ in range(200):
        p0 = H + np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.10, 0.20)])
        y0 = {sd: project(cams[sd].M, p0) for sd in SIDES}
        s = _s_vector(y0, {sd: project(cams[sd].M, H) for sd in SIDES})
        inside = all(20 < y0[sd][0] < 620 and 20 < y0[sd][1] < 460 for sd in SIDES)
        if np.all(b - A @ s >= 15.0) and inside:
            break
    else:
        raise RuntimeError(f"seed {seed}: no start point inside the approach region")
    return Scene(cams, nominal, H, p0, approach, align, A, b)


def _cameras(rng: np.random.Generator, H: np.ndarray, baseline_m: float) -> dict:
    """Two cameras ``baseline_m`` apart, 0.8-1.1 m from ``H``, looking near it."""
    az = np.deg2rad(rng.uniform(-20, 20))
    el = np.deg2rad(rng.uniform(25, 40))
    dist = rng.uniform(0.8, 1.1)
    fwd = np.array([-np.cos(el) * np.cos(az), -np.cos(el) * np.sin(az), np.sin(el)])  # H -> cams
    mid = H + dist * fwd
    side_dir = np.cross(np.array([0.0, 0.0, 1.0]), fwd)
    side_dir /= np.linalg.norm(side_dir)
    cams = {}
    for sgn, side in ((1.0, "left"), (-1.0, "right")):
        eye = mid + sgn * 0.5 * baseline_m * side_dir
        tgt = H + rng.normal(scale=0.02, size=3) + np.array([0, 0, 0.05])
        cams[side] = look_at(eye, tgt, f_px=rng.uniform(550, 850))
    return cams


def _approach_rows(
    cams: dict, H: np.ndarray, approach: np.ndarray, inside_px: float
) -> tuple[np.ndarray, np.ndarray]:
    """The approach relation per view, ``A s <= b`` on the 8-vector: ``v_peg <= v_hole -
    delta`` (the target ``inside_px`` inside) and ``|u_peg - u_hole| <= 80`` px."""
    rows, bs = [], []
    for k, side in enumerate(SIDES):
        M = cams[side].M
        yh, ya = project(M, H), project(M, approach)
        delta = (yh[1] - ya[1]) - inside_px
        r = np.zeros(8)
        r[4 * k + 1], r[4 * k + 3] = 1.0, -1.0
        rows.append(r)
        bs.append(-delta)
        for sg in (1.0, -1.0):
            r = np.zeros(8)
            r[4 * k + 0], r[4 * k + 2] = sg, -sg
            rows.append(r)
            bs.append(80.0)
    return np.asarray(rows), np.asarray(bs)


def _s_vector(yp, yh) -> np.ndarray:
    return np.concatenate([np.r_[yp[s], yh[s]] for s in SIDES])


@dataclass(frozen=True)
class RunResult:
    final_err_px: dict[str, float]  # true (noise-free) error per view at the end of alignment
    approach_err_px: dict[str, float]  # at the end of the approach phase
    max_violation_px: float  # largest approach-relation violation (true pixels), >= 0
    M_rel_err: dict[str, float]  # final relative error of M_hat up to scale
    M0_rel_err: dict[str, float]
    converge_time_s: float  # alignment: time after which err < 0.3 px in both views (inf if never)
    tick_us: np.ndarray
    solve_us: np.ndarray
    statuses: dict[str, int]
    excitation_m: np.ndarray
    relation_active_ticks: int  # ticks with an approach-relation row active in the QP


def run(
    seed: int,
    settings: ControllerSettings | None = None,
    *,
    calibrated: bool = False,
    noise_px: float = 0.1,
    approach_s: float = 10.0,
    align_s: float = 8.0,
    dt: float = 1.0 / 30.0,
    barrier: bool = True,
    excite_s: float = 0.0,
    inside_px: float = 4.0,
) -> RunResult:
    """One seed. ``excite_s`` > 0 first moves the point along a small 3-D Lissajous curve
    (+-2 cm) for that long, with the controller ticking (its estimator sees the samples)
    but its command ignored: an identification motion, to see what persistent excitation
    does to the estimate of M."""
    sc = make_scene(seed, inside_px=inside_px)
    Mt = {s: sc.cams[s].M for s in SIDES}
    servo = _servo(sc, settings, calibrated=calibrated)
    rng = np.random.default_rng(10_000 + seed)
    yh_true = {s: project(Mt[s], sc.hole) for s in SIDES}
    A, b = (sc.A, sc.b) if barrier else (np.zeros((0, 8)), np.zeros(0))
    g_app = Goal({s: project(Mt[s], sc.approach) for s in SIDES}, A, b, name="approach")
    g_al = Goal({s: project(Mt[s], sc.align) for s in SIDES}, name="alignment")
    p = _excite(servo, sc.p0.copy(), Mt, yh_true, rng, excite_s=excite_s, dt=dt, noise_px=noise_px)
    log = _Log()
    n_app, n_al = int(round(approach_s / dt)), int(round(align_s / dt))
    for k in range(n_app + n_al):
        goal = g_app if k < n_app else g_al
        y_true = {s: project(Mt[s], p) for s in SIDES}
        if k < n_app:
            h = sc.b - sc.A @ _s_vector(y_true, yh_true)
            log.max_viol = max(log.max_viol, float(-h.min()))
        y = {s: y_true[s] + rng.normal(scale=noise_px, size=2) for s in SIDES}
        yh = {s: yh_true[s] + rng.normal(scale=noise_px, size=2) for s in SIDES}
        qd, rec = servo.tick(p, y, yh, goal, dt)
        log.on_tick(rec)
        p = p + dt * qd
        errs = {s: float(np.linalg.norm(project(Mt[s], p) - goal.y_star[s])) for s in SIDES}
        log.on_error(errs, k - n_app, dt)
    est = servo.estimates()
    return RunResult(
        final_err_px=log.errs,
        approach_err_px=log.app_err,
        max_violation_px=max(log.max_viol, 0.0),
        M_rel_err={s: float("nan") if calibrated else relative_error(est[s], Mt[s]) for s in SIDES},
        M0_rel_err={s: relative_error(sc.nominal[s].M, Mt[s]) for s in SIDES},
        converge_time_s=log.t_conv,
        tick_us=np.asarray(log.ticks) * 1e6,
        solve_us=np.asarray(log.solves) * 1e6,
        statuses=log.status,
        excitation_m=servo.estimators["left"].excitation(),
        relation_active_ticks=log.active_ticks,
    )


def _servo(sc: Scene, settings: ControllerSettings | None, *, calibrated: bool) -> StereoServo:
    """The stereo servo on a point mass from the scene's rough cameras (the calibrated
    baseline gets the true ones)."""
    settings = settings or ControllerSettings()
    if calibrated:
        settings = settings.model_copy(update={"law": "calibrated"})
    return StereoServo(
        PointMassModel(),
        sc.nominal["left"].M,
        sc.nominal["right"].M,
        settings,
        M_true={s: sc.cams[s].M for s in SIDES} if calibrated else None,
    )


@dataclass
class _Log:
    """What :func:`run` gathers tick by tick."""

    ticks: list = field(default_factory=list)
    solves: list = field(default_factory=list)
    status: dict = field(default_factory=dict)
    active_ticks: int = 0
    max_viol: float = 0.0
    errs: dict = field(default_factory=dict)  # the true error now, per view [px]
    app_err: dict = field(default_factory=dict)  # ... at the end of approach
    t_conv: float = float("inf")

    def on_tick(self, rec) -> None:
        self.ticks.append(rec.tick_time_s)
        self.solves.append(rec.solve_time_s)
        self.status[rec.status] = self.status.get(rec.status, 0) + 1
        if any(a.startswith("relation") for a in rec.active):
            self.active_ticks += 1

    def on_error(self, errs: dict, k_align: int, dt: float) -> None:
        """``k_align``: the tick's index in alignment (negative in approach)."""
        self.errs = errs
        if k_align == -1:
            self.app_err = errs
        if k_align >= 0:
            if max(errs.values()) < 0.3:
                if not np.isfinite(self.t_conv):
                    self.t_conv = (k_align + 1) * dt
            else:
                self.t_conv = float("inf")


def _excite(servo, p, Mt, yh_true, rng, *, excite_s: float, dt: float, noise_px: float):
    """The identification motion (``excite_s`` of a +-2 cm Lissajous curve, the controller
    ticking on the noisy points with its command ignored); returns the point after it."""
    for k in range(int(round(excite_s / dt))):
        y = {s: project(Mt[s], p) + rng.normal(scale=noise_px, size=2) for s in SIDES}
        yh = {s: yh_true[s] + rng.normal(scale=noise_px, size=2) for s in SIDES}
        servo.tick(p, y, yh, Goal(y), dt)
        t = k * dt
        w = 2 * np.pi / max(excite_s, 1e-9)
        p = p + dt * 0.02 * w * np.array(
            [np.cos(w * t), 2 * np.cos(2 * w * t), 3 * np.cos(3 * w * t)]
        )
    return p
