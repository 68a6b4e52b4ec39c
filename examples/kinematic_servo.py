"""Shows the adaptive stereo servo on its own: a point moved by its commanded velocity, two
cameras the controller only knows from a guess 30 % / 15 deg / 10 cm off, the approach
relation kept by the QP (no simulator, a few seconds)."""

from qpservo.settings.controller import ControllerSettings
from qpservo.testing import kinsim

for seed in range(3):
    r = kinsim.run(seed, ControllerSettings())
    err = ", ".join(f"{s} {e:.3f}" for s, e in r.final_err_px.items())
    est = ", ".join(f"{s} {r.M0_rel_err[s]:.2f} -> {r.M_rel_err[s]:.2f}" for s in r.M_rel_err)
    print(
        f"seed {seed}: final image error [px] {err}; camera estimate error {est}; "
        f"max approach violation {r.max_violation_px:.3f} px"
    )
