import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from qpservo.task.spec import Task  # noqa: E402


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    """Four 64x48 renders of the cylinder cell (a dataset folder)."""
    from sim.dataset import render_split

    root = tmp_path_factory.mktemp("tinyseg")
    render_split([Task.from_yaml("tasks/cylinder.yaml")], root, "train", 4, size=(64, 48))
    return root
