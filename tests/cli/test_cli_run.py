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
