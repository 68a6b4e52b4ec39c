"""``qpservo run`` input errors: one line on stderr, exit status 2, before anything moves."""

import pytest

from qpservo.cli.main import main


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "tasks/cylinder.yaml", "--image-size", "abc"],
        ["run", "tasks/cylinder.yaml", "--image-size", "0x240"],
        ["run"],
        ["bench", "--image-size", "320x"],
    ],
)
def test_usage_errors_exit_2_with_one_line(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "error:" in err, err


def test_an_unwritable_out_is_refused_before_the_world_opens(tmp_path, capsys, monkeypatch):
    import qpservo.run.runner as runner

    def no_world(*a, **kw):
        raise AssertionError("the world was opened")

    monkeypatch.setattr(runner, "open_world", no_world)
    blocker = tmp_path / "file"
    blocker.write_text("")
    rc = main(["run", "tasks/cylinder.yaml", "--out", str(blocker / "run")])
    assert rc == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "choose a writable --out" in err, err


EMPTY = '    relation: "|u_peg - u_hole| < 3 and v_peg < v_hole - 5000"'


def _variant(tmp_path, old: str, new: str):
    text = open("tasks/cylinder.yaml", encoding="utf-8").read()
    assert old in text
    path = tmp_path / "variant.yaml"
    path.write_text(text.replace(old, new), encoding="utf-8")
    return str(path)


def test_task_check_and_run_reject_an_empty_region_before_anything_moves(tmp_path, capsys):
    from qpservo.task.regions import empty_regions
    from qpservo.task.spec import Task

    path = _variant(tmp_path, '    relation: "|u_peg - u_hole| < 3"', EMPTY)
    (empty,) = empty_regions(Task.from_yaml(path))
    assert empty.phase == "insertion"
    assert main(["task", "check", path]) == 2
    assert "cannot hold anywhere in a 640x480 image" in capsys.readouterr().err
    assert main(["run", path, "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "'insertion'" in err
    assert not (tmp_path / "r").exists()
    assert empty_regions(Task.from_yaml("tasks/cylinder.yaml")) == []


def test_run_rejects_a_non_finite_number_in_one_line(tmp_path, capsys):
    path = _variant(tmp_path, "  insertion_speed_m_s: 0.02", "  insertion_speed_m_s: .inf")
    assert main(["run", path, "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "insertion_speed_m_s" in err, err
