"""`qpservo relations check` and `qpservo task check`: output, JSON and exit codes."""

import io
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# see tests/task/test_task.py: keep tests/relations/ from shadowing the relations package
sys.path.insert(0, str(ROOT))

import pytest  # noqa: E402

from qpservo.cli import main  # noqa: E402

APPROACH = "|u_peg - u_hole| < 50\n    and v_peg > v_hole + 100"


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_relations_check_table(capsys):
    code, out, err = run(capsys, "relations", "check", APPROACH)
    assert code == 0 and err == ""
    assert "6 inequality row(s) A s <= b, 0 equality row(s)" in out
    assert "u_peg_l v_peg_l u_hole_l v_hole_l u_peg_r v_peg_r u_hole_r v_hole_r" in out
    assert "u_peg_l - u_hole_l < 50" in out
    assert "-v_peg_r + v_hole_r < -100" in out
    assert "both-mixed" not in out


def test_relations_check_params(capsys):
    code, out, _ = run(
        capsys, "relations", "check", "v_peg < v_hole - delta", "--param", "delta=100"
    )
    assert code == 0
    assert "params: delta=100" in out
    assert "v_peg_l - v_hole_l < -100" in out


def test_relations_check_json(capsys):
    code, out, _ = run(capsys, "relations", "check", "u_peg = u_hole and u_peg_l < 5", "--json")
    assert code == 0
    data = json.loads(out)
    assert data["ok"] is True
    assert data["columns"][0] == "u_peg_l" and len(data["columns"]) == 8
    kinds = [r["kind"] for r in data["rows"]]
    assert kinds == ["ineq", "eq", "eq"]
    ineq = data["rows"][0]
    assert ineq == {
        "kind": "ineq",
        "index": 0,
        "coefficients": {"u_peg_l": 1.0},
        "bound": 5.0,
        "strict": True,
        "view": "left",
        "span": [19, 30],
        "source": "u_peg_l < 5",
    }


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("|u_peg - u_hole| > 50", "not convex"),
        ("u_peg < 1 or v_peg < 2", "not convex"),
        ("u_peg != 3", "not convex"),
        ("u_peg * u_hole < 1", "not linear"),
        ("u_pge < 1", "unknown name"),
        ("u_peg <", "malformed"),
        ("u_peg < 1e999", "not finite"),
    ],
)
def test_relations_check_bad_relation_exits_2(capsys, text, reason):
    code, out, err = run(capsys, "relations", "check", text)
    assert code == 2
    assert out == ""
    assert err.startswith(f"bad relation: {reason} at character ")
    assert "^" in err


def test_relations_check_bad_relation_json(capsys):
    code, out, err = run(capsys, "relations", "check", "|u_peg| > 3", "--json")
    assert code == 2
    data = json.loads(out)
    assert data["ok"] is False and data["reason"] == "not convex" and data["pos"] == 0
    assert "not convex" in err


@pytest.mark.parametrize(
    ("param", "needle"),
    [("delta", "NAME=VALUE"), ("delta=abc", "not a number"), ("delta=inf", "not finite"),
     ("u_peg=3", "shadow")],
)  # fmt: skip
def test_relations_check_bad_param_exits_2(capsys, param, needle):
    code, _, err = run(capsys, "relations", "check", "u_peg < delta", "--param", param)
    assert code == 2
    assert needle in err


def test_relations_check_unknown_param_exits_2(capsys):
    code, _, err = run(capsys, "relations", "check", "u_peg < delta", "--param", "delt=1")
    assert code == 2
    assert "unknown name 'delta'" in err and "did you mean 'delt'" in err


def test_relations_check_stdin(capsys, monkeypatch):
    monkeypatch.setattr(sys, "stdin", io.StringIO('"u_peg < 3."\n'))
    code, out, _ = run(capsys, "relations", "check", "-")
    assert code == 0 and "u_peg_r < 3" in out


def test_task_check_ok(capsys):
    files = [str(p) for p in sorted((ROOT / "tasks").glob("*.yaml"))]
    code, out, err = run(capsys, "task", "check", *files)
    assert code == 0, err
    for f in files:
        assert f"ok   {f}" in out
    assert "insertion [insertion] relation, 4 ineq + 0 eq rows" in out


def test_task_check_show_and_json(capsys):
    f = str(ROOT / "tasks" / "cylinder.yaml")
    code, out, _ = run(capsys, "task", "check", f, "--show")
    assert code == 0 and "u_peg_l - u_hole_l < 3" in out
    code, out, _ = run(capsys, "task", "check", f, "--json")
    assert code == 0
    (report,) = json.loads(out)
    assert report["ok"] and [p["source"] for p in report["phases"]] == [
        "selector", "selector", "literal", "none"]  # fmt: skip
    assert report["phases"][2]["compiled"]["n_ineq"] == 4


def test_task_check_bad_file_exits_2(capsys, tmp_path):
    good = ROOT / "tasks" / "cylinder.yaml"
    bad = tmp_path / "bad.yaml"
    bad.write_text(good.read_text().replace('"|u_peg - u_hole| < 3"', '"|u_peg - u_hole| > 3"'))
    code, out, err = run(capsys, "task", "check", str(good), str(bad))
    assert code == 2
    assert f"ok   {good}" in out
    assert f"FAIL {bad}: 1 problem" in err
    assert "phases[2].relation (line" in err and "not convex" in err
    code, out, err = run(capsys, "task", "check", str(tmp_path / "missing.yaml"))
    assert code == 2 and "cannot read" in err


def test_group_without_subcommand_prints_help(capsys):
    code, out, _ = run(capsys, "relations")
    assert code == 2 and "check" in out


def test_console_script_subprocess():
    exe = ROOT / ".venv" / "bin" / "qpservo"
    if not exe.exists():
        pytest.skip(f"{exe} not built (run make setup)")
    ok = subprocess.run(
        [str(exe), "relations", "check", APPROACH, "--json"],
        capture_output=True, text=True, timeout=60, cwd=ROOT,
    )  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["n_ineq"] == 6
    bad = subprocess.run(
        [str(exe), "relations", "check", "|u_peg - u_hole| > 50"],
        capture_output=True, text=True, timeout=60, cwd=ROOT,
    )  # fmt: skip
    assert bad.returncode == 2
    assert "not convex" in bad.stderr and "^" in bad.stderr
