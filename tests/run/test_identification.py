"""The identification motion: a closed curve that starts and ends at rest, checked by
finite differences; in the real loop it runs first, inside the QP, and the estimate ends
closer to the true cameras than the rough guess."""

import numpy as np
import pytest

from qpservo.run.identification import IdentificationMotion
from qpservo.run.runner import EpisodeOptions, run_episode_file
from qpservo.settings.controller import IdentificationSettings
from qpservo.testing.tasks import small_task


def motion(T=3.0, A=0.01):
    return IdentificationMotion(IdentificationSettings(duration_s=T, amplitude_m=A))


def test_velocity_is_the_derivative_of_the_displacement():
    m = motion()
    h = 1e-6
    for t in np.linspace(0.01, 2.99, 37):
        fd = (m.displacement(t + h) - m.displacement(t - h)) / (2 * h)
        np.testing.assert_allclose(m.velocity(t), fd, atol=1e-7)


def test_closed_at_rest_rising_and_within_its_speed_bound():
    m = motion()
    for t in (0.0, 3.0):
        np.testing.assert_allclose(m.displacement(t), 0.0, atol=1e-12)
        np.testing.assert_allclose(m.velocity(t), 0.0, atol=1e-12)
    ts = np.linspace(0, 3, 3001)
    d = np.array([m.displacement(t) for t in ts])
    assert d.min() >= -1e-12 and d.max() <= 0.02 + 1e-12  # never below the start, 2 A span
    speed = max(np.linalg.norm(m.velocity(t)) for t in ts)
    assert 0.5 * m.peak_speed_m_s < speed <= m.peak_speed_m_s
    assert not m.velocity(3.5).any() and not m.displacement(-1.0).any()


def test_a_zero_length_motion_is_refused():
    with pytest.raises(ValueError, match="duration_s > 0"):
        IdentificationMotion(IdentificationSettings(duration_s=0.0))


def test_the_episode_identifies_first_and_the_estimate_improves(tmp_path):
    task = small_task()
    ctrl = task.controller.model_copy(
        update={"identification": IdentificationSettings(duration_s=4.0, amplitude_m=0.02)}
    )
    task = task.model_copy(update={"controller": ctrl})
    opts = EpisodeOptions(image_size=(320, 240), progress=False, video=False, seed=0)
    report = run_episode_file(task, out_dir=tmp_path, options=opts)
    assert report["success"] is True, report["stop_reason"]
    phases = report["phases"]
    assert [p["name"] for p in phases[:2]] == ["identification", "approach"]
    ident = phases[0]
    assert ident["end_s"] - ident["start_s"] == pytest.approx(4.0, abs=0.05)
    assert "identification motion done" in ident["reason"]
    before, after = report["estimate_error_initial"], ident["estimate_error"]
    for s in ("left", "right"):
        assert after[s] < 0.6 * before[s], (before, after)  # 640x480: ~0.1x (bench)
