"""Eye-in-hand task files: both shipped files load; errors name the key; modes are told
apart; the stereo loader points a port task at its own schema."""

from __future__ import annotations

import pytest

from qpservo.task.eye_in_hand import EyeInHandTask, task_mode
from qpservo.task.port import PortSpec
from qpservo.task.spec import Task, TaskError


def test_shipped_task_files_load():
    keyed = EyeInHandTask.from_yaml("tasks/refuel_port.yaml")
    keyless = EyeInHandTask.from_yaml("tasks/refuel_port_keyless.yaml")
    assert keyed.port.keyed and not keyless.port.keyed
    assert keyed.desired_distance_m == 0.15 and keyed.success.lateral_mm == 0.5
    assert task_mode("tasks/refuel_port.yaml") == "eye_in_hand"
    assert task_mode("tasks/cylinder.yaml") == "stereo"
    assert len(keyed.port.region_contours()) == 3 and len(keyless.port.region_contours()) == 2


def test_bad_files_name_the_key(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("mode: eye_in_hand\nname: x\ndescription: d\nport: {keyd: true}\n")
    with pytest.raises(TaskError, match=r"port\.keyd"):
        EyeInHandTask.from_yaml(p)
    with pytest.raises(ValueError, match="hinge block must lie outside"):
        PortSpec(hinge_inner_m=0.01)
    with pytest.raises(TaskError, match="load it with qpservo.task.eye_in_hand"):
        Task.from_yaml("tasks/refuel_port.yaml")
