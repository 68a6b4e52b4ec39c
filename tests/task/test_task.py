"""qpservo.task.spec: the Task/Phase API, YAML round trips, validation messages."""

import sys
from pathlib import Path

# pytest puts tests/ first on sys.path for this file, where the folder tests/relations/
# (no __init__.py) would be picked up as a namespace package before the editable install's
# finder sees the real `relations`: put the repository root in front of it.
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import yaml  # noqa: E402

import relations  # noqa: E402
from qpservo.task.spec import ObjectSpec, Phase, Task, TaskError  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
# stereo task files (eye-in-hand ones, mode: eye_in_hand, have their own schema and tests)
TASK_FILES = sorted(
    p
    for p in (ROOT / "tasks").glob("*.yaml")
    if "\nmode: eye_in_hand" not in p.read_text() and "_tight" not in p.stem
)
TIGHT_FILES = sorted((ROOT / "tasks").glob("*_tight*.yaml"))


def make_task(**changes):
    base = dict(
        name="demo",
        description="Insert the peg into the hole.",
        peg=ObjectSpec.peg("cylinder", 0.040),
        hole=ObjectSpec.hole("cylinder", 0.045),
        params={"delta": 100, "lateral": 50},
        phases=[
            Phase.selected("approach", "|u_peg - u_hole| < lateral and v_peg < v_hole - delta"),
            Phase.selected("alignment", "u_peg = u_hole and v_peg = v_hole - 30"),
            Phase.literal("insertion", "|u_peg - u_hole| < 3"),
            Phase.release(),
        ],
    )
    base.update(changes)
    return Task(**base)


def test_task_files_present():
    assert {p.stem for p in TASK_FILES} >= {"cylinder", "square", "hexagon"}


@pytest.mark.parametrize("path", TASK_FILES, ids=lambda p: p.stem)
def test_yaml_round_trip(path, tmp_path):
    task = Task.from_yaml(path)
    out = tmp_path / path.name
    text = task.to_yaml(out)
    assert out.read_text(encoding="utf-8") == text
    again = Task.from_yaml(out)
    assert again == task
    assert again.to_yaml() == text  # a fixed point
    assert Task.from_dict(yaml.safe_load(text)) == task
    compact = Task.from_yaml_text(task.to_yaml(exclude_defaults=True))
    assert compact == task


@pytest.mark.parametrize("path", TASK_FILES, ids=lambda p: p.stem)
def test_task_files_paper_geometry_and_phases(path):
    task = Task.from_yaml(path)
    assert task.peg.shape == task.hole.shape == path.stem
    assert task.peg.size_m == pytest.approx(0.040)
    assert task.hole.size_m == pytest.approx(0.045)
    assert task.phase_names == ("approach", "alignment", "insertion", "release")
    assert [p.kind for p in task.phases] == ["approach", "alignment", "insertion", "release"]
    for ph in task.phases:
        assert ph.source in ("literal", "selector", "none")
        if ph.relation is not None:
            assert task.compile_phase(ph.name).n_ineq + task.compile_phase(ph.name).n_eq > 0
        if ph.template is not None:
            assert isinstance(task.compile_template(ph.name), relations.Compiled)


@pytest.mark.parametrize("path", TIGHT_FILES, ids=lambda p: p.stem)
def test_tight_task_files_have_the_stated_radial_clearance(path):
    task = Task.from_yaml(path)
    shape = path.stem.split("_")[0]
    paper = Task.from_yaml(ROOT / "tasks" / f"{shape}.yaml")
    assert task.peg.shape == task.hole.shape == shape
    assert task.peg == paper.peg and task.phases == paper.phases
    flat = {"cylinder": 0.5, "square": 0.5, "hexagon": 3**0.5 / 2}[shape]  # inradius / size
    clearance = flat * (task.hole.size_m - task.peg.size_m)
    assert clearance == pytest.approx(0.00025 if path.stem.endswith("0p25") else 0.0005, abs=1e-7)


def test_names_other_code_reads():
    t = Task.from_yaml(ROOT / "tasks" / "cylinder.yaml")
    ph = t.phases[0]
    for attr in ("relation", "template", "from_selector", "kind", "tolerance_px", "dwell_s",
                 "timeout_s"):  # fmt: skip
        getattr(ph, attr)
    for attr in ("params", "peg", "hole", "perception", "selector", "controller", "scene"):
        getattr(t, attr)


def test_python_api():
    t = make_task()
    assert t.phase("insertion").relation == "|u_peg - u_hole| < 3"
    assert t.phase("approach").kind == "approach"  # kind defaults to the name
    assert t.phase("release").source == "none"
    assert t.params == {"delta": 100.0, "lateral": 50.0}
    c = t.compile_phase("insertion")
    assert c.A.shape == (4, 8)
    assert c.holds({"u_peg": 10, "u_hole": 12}) and not c.holds({"u_peg": 10, "u_hole": 13})
    with pytest.raises(KeyError, match="phases: \\['approach'"):
        t.phase("hover")
    custom = Phase.literal("hover", "v_peg < v_hole - 20", kind="approach", dwell_s=1.0)
    t2 = t.replace(phases=[custom, *t.phases])
    assert t2.phase_names[0] == "hover" and t2.phases[0].dwell_s == 1.0
    assert t.phase_names[0] == "approach"  # the original is unchanged (frozen)
    with pytest.raises(Exception):  # noqa: B017 - pydantic's frozen-instance error
        t.name = "x"  # type: ignore[misc]


def test_phase_relation_text():
    t = make_task()
    assert t.phase_relation_text("insertion") == "|u_peg - u_hole| < 3"
    assert t.phase_relation_text("insertion", {"insertion": "u_peg < 1"}) == (
        "|u_peg - u_hole| < 3"
    )  # a literal relation wins
    assert t.phase_relation_text("approach") is None
    sel = {"approach": "|u_peg - u_hole| < 40 and v_peg < v_hole - delta"}
    assert t.phase_relation_text("approach", sel) == sel["approach"]
    assert t.phase_relation_text("alignment", sel) is None
    assert t.phase_relation_text("release", sel) is None
    c = t.compile_phase("approach", sel)
    np.testing.assert_array_equal(sorted(c.b), [-100, -100, 40, 40, 40, 40])
    with pytest.raises(relations.RelationError):
        t.compile_phase("approach", {"approach": "|u_peg - u_hole| > 40"})


# ------------------------------------------------------------------ validation errors
def write_variant(tmp_path, edit):
    data = yaml.safe_load((ROOT / "tasks" / "cylinder.yaml").read_text())
    edit(data)
    path = tmp_path / "variant.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def problems(path):
    with pytest.raises(TaskError) as ei:
        Task.from_yaml(path)
    err = ei.value
    assert str(path) in str(err)
    assert isinstance(err, ValueError)
    return err


def test_bad_relation_names_file_key_line_and_reason(tmp_path):
    def edit(d):
        d["phases"][2]["relation"] = "|u_peg - u_hole| > 3"

    path = write_variant(tmp_path, edit)
    err = problems(path)
    (p,) = err.problems
    assert p.path == "phases[2].relation"
    lines = path.read_text().splitlines()
    assert "relation:" in lines[p.line - 1]
    msg = str(err)
    assert "phases[2].relation" in msg and "not convex" in msg and "^" in msg


def test_bad_template_uses_params(tmp_path):
    def edit(d):
        d["phases"][0]["template"] = "|u_peg - u_hole| < laterl"

    err = problems(write_variant(tmp_path, edit))
    assert err.problems[0].path == "phases[0].template"
    assert "did you mean 'lateral'" in str(err)


def test_template_compiles_only_with_its_params(tmp_path):
    def edit(d):
        del d["params"]["delta"]

    err = problems(write_variant(tmp_path, edit))
    assert "unknown name 'delta'" in str(err)


@pytest.mark.parametrize(
    ("edit", "path", "needle"),
    [
        (lambda d: d["peg"].update(size_m=-1), "peg.size_m", "greater than 0"),
        (lambda d: d["phases"][0].update(templat="x"), "phases[0].templat",
         "did you mean 'template'"),
        (lambda d: d.update(colour="red"), "colour", "unknown key"),
        (lambda d: d.pop("peg"), "peg", "required key is missing"),
        (lambda d: d["phases"][2].pop("relation"), "phases[2]", "needs a 'relation'"),
        (lambda d: d["phases"][2].update(from_selector=True), "phases[2]", "keep one"),
        (lambda d: d["phases"][2].update(template="u_peg < 1"), "phases[2]",
         "only used by the selector"),
        (lambda d: d["phases"][0].pop("template"), "phases[0]", "no 'template'"),
        (lambda d: d["phases"][1].update(kind="hover"), "phases[1].kind", "Input should be"),
        (lambda d: d["phases"][1].update(name="approach"), "phases[1].name", "duplicate phase"),
        (lambda d: d["params"].update(u_peg=3), "params", "shadow"),
        (lambda d: d["params"].update(big=float("inf")), "params.big", "finite number"),
        (lambda d: d["controller"].update(gain=float("inf")), "controller.gain", "finite number"),
        (lambda d: d["peg"].update(size_m=float("nan")), "peg.size_m", "finite number"),
        (lambda d: d.update(phases=[]), "phases", "at least 1"),
    ],
)  # fmt: skip
def test_validation_problems(tmp_path, edit, path, needle):
    err = problems(write_variant(tmp_path, edit))
    assert any(p.path == path for p in err.problems), str(err)
    assert needle in str(err)


def test_release_may_come_from_nothing_but_others_may_not():
    Phase(name="release")
    with pytest.raises(TaskError, match="needs a 'relation'"):
        Phase(name="approach")
    with pytest.raises(TaskError, match="kind"):
        Phase.literal("hover", "u_peg < 1")  # no kind and the name is not a kind


def test_python_construction_errors_are_task_errors():
    with pytest.raises(TaskError) as ei:
        make_task(phases=[Phase.literal("insertion", "u_peg * u_hole < 3")])
    assert ei.value.problems[0].path == "phases[0].relation"
    assert "not linear" in str(ei.value)


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(TaskError, match="cannot read"):
        Task.from_yaml(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [1\n")
    with pytest.raises(TaskError, match="not valid YAML") as ei:
        Task.from_yaml(bad)
    assert ei.value.problems[0].line is not None
    bad.write_text("")
    with pytest.raises(TaskError, match="empty"):
        Task.from_yaml(bad)
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(TaskError, match="mapping"):
        Task.from_yaml(bad)
    text = (ROOT / "tasks" / "cylinder.yaml").read_text() + "name: again\n"
    bad.write_text(text)
    with pytest.raises(TaskError, match="duplicate key") as ei:
        Task.from_yaml(bad)
    assert ei.value.problems[0].line == len(text.splitlines())


def test_task_and_error_pickle():
    import pickle

    t = make_task()
    assert pickle.loads(pickle.dumps(t)) == t
    with pytest.raises(TaskError) as ei:
        make_task(phases=[Phase.literal("insertion", "u_peg * u_hole < 3")])
    err = pickle.loads(pickle.dumps(ei.value))
    assert str(err) == str(ei.value) and err.problems == ei.value.problems
