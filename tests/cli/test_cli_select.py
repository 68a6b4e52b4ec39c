"""``qpservo select`` (the module is registered by qpservo.cli once listed there)."""

import argparse
import json

import imageio.v3 as iio

from qpservo.cli import select as cli_select
from qpservo.testing.synth import LEFT, RIGHT, Scene, render


def parse(argv):
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers()
    cli_select.add_commands(sub)
    return ap.parse_args(argv)


def test_select_on_image_files(tmp_path, capsys):
    for name, cam in (("l.png", LEFT), ("r.png", RIGHT)):
        iio.imwrite(tmp_path / name, render(Scene(), cam)[0])
    out = tmp_path / "sel.json"
    args = parse(
        [
            "select",
            "tasks/cylinder.yaml",
            "--left",
            str(tmp_path / "l.png"),
            "--right",
            str(tmp_path / "r.png"),
            "--json",
            str(out),
        ]
    )
    assert args.func(args) == 0
    text = capsys.readouterr().out
    assert "peg_bottom_center" in text and "approach:" in text
    assert json.loads(out.read_text())["backend"] == "geometric"


def test_missing_file_is_exit_2(tmp_path, capsys):
    args = parse(
        [
            "select",
            "tasks/cylinder.yaml",
            "--left",
            str(tmp_path / "nope.png"),
            "--right",
            str(tmp_path / "nope.png"),
        ]
    )
    assert args.func(args) == 2
    assert "does not exist" in capsys.readouterr().err
