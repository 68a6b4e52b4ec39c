"""Selection validation and the geometric selector on synthetic stereo images."""

import numpy as np
import pytest

from qpservo.perception.observe import observe
from qpservo.selectors import (
    ChosenPoint,
    GeometricSelector,
    ObjectSelection,
    Selection,
    SelectionError,
    make_selector,
    select,
)
from qpservo.task.spec import Task
from qpservo.testing.synth import LEFT, RIGHT, Scene, render


@pytest.fixture(scope="module")
def pair():
    task = Task.from_yaml("tasks/square.yaml")
    sc = Scene(shape="square", peg_yaw=0.6, hole_yaw=0.2)
    (li, _, lt), (ri, _, rt) = render(sc, LEFT), render(sc, RIGHT)
    return task, {"left": li, "right": ri}, {"left": lt, "right": rt}


def obj_sel(sem, uv=(100.0, 100.0), n_core=4, n_feat=3):
    feats = {f"f{i}": (10.0 + i, 20.0) for i in range(n_feat)}
    core = {f"c{i}": (30.0 + i, 40.0) for i in range(n_core)}
    return ObjectSelection(feats, core, ChosenPoint(sem, sem, uv, ((1.0, 2.0),)))


def make(**kw):
    args = dict(
        peg={v: obj_sel("peg_bottom_center") for v in ("left", "right")},
        hole={v: obj_sel("hole_top_center") for v in ("left", "right")},
        relations={"approach": "|u_peg - u_hole| < lateral"},
        image_size=(640, 480),
        params={"lateral": 50},
    )
    args.update(kw)
    return Selection(**args)


def test_a_valid_selection_is_frozen_and_compiled():
    s = make()
    assert s.compiled["approach"].n_ineq == 4
    assert s.targets()["left"].tolist() == [100, 100, 100, 100]
    with pytest.raises(AttributeError):
        s.backend = "x"
    with pytest.raises(TypeError):
        s.relations["approach"] = "u_peg < 0"
    d = s.to_dict()
    assert d["peg"]["left"]["chosen"]["description"].startswith("centre of the peg's bottom")


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(peg={"left": obj_sel("peg_bottom_center")}), "both views"),
        (dict(peg={v: obj_sel("peg_lowest") for v in ("left", "right")}), "must be"),
        (dict(peg={v: obj_sel("peg_bottom_center", n_core=3) for v in ("left", "right")}), "4"),
        (dict(peg={v: obj_sel("peg_bottom_center", n_feat=9) for v in ("left", "right")}), "8"),
        (
            dict(peg={v: obj_sel("peg_bottom_center", (np.nan, 1)) for v in ("left", "right")}),
            "not finite",
        ),
        (
            dict(peg={v: obj_sel("peg_bottom_center", (700, 1)) for v in ("left", "right")}),
            "outside",
        ),
        (dict(relations={"approach": "u_peg * v_peg < 3"}), "rejected by the DSL"),
        (dict(relations={"approach": "__import__('os')"}), "rejected by the DSL"),
        (dict(relations={"approach": "u_peg < nope"}), "rejected by the DSL"),
    ],
)
def test_invalid_selections_are_refused(kw, match):
    with pytest.raises(SelectionError, match=match):
        make(**kw)


def test_geometric_selector_picks_the_semantic_points(pair):
    task, images, truth = pair
    sel = GeometricSelector().select(task, images)
    obs = observe(task, images)
    for v in ("left", "right"):
        assert np.allclose(sel.point("peg", v), obs[v].semantic["peg"]["peg_bottom_center"])
        assert np.allclose(sel.point("hole", v), obs[v].semantic["hole"]["hole_top_center"])
        # the synthetic renderer knows the true projections
        assert np.hypot(*(sel.point("peg", v) - truth[v]["peg"])) < 1.5
        assert np.hypot(*(sel.point("hole", v) - truth[v]["hole"])) < 1.0
        for o in ("peg", "hole"):
            os_ = getattr(sel, o)[v]
            assert 1 <= len(os_.features) <= 8 and len(os_.core) == 4
            assert os_.chosen.support, "the chosen point names supporting candidates"
            cands = {tuple(c) for c in obs[v].candidates[o]}
            assert all(tuple(p) in cands for p in os_.features.values())
    assert sel.relations == {p.name: p.template for p in task.phases if p.from_selector}
    assert sel.backend == "geometric"


def test_select_uses_the_task_backend(pair):
    task, images, _ = pair
    assert isinstance(make_selector(task), GeometricSelector)
    assert select(task, images).backend == "geometric"
    bad = task.model_copy(
        update={"selector": task.selector.model_copy(update={"backend": "replay"})}
    )
    with pytest.raises(SelectionError, match="transcript"):
        make_selector(bad)


def test_missing_template_is_a_clear_error(pair):
    task, images, _ = pair
    phases = [
        p.model_copy(update={"template": None}) if p.from_selector else p for p in task.phases
    ]
    with pytest.raises(SelectionError, match="no template"):
        GeometricSelector().select(task.model_copy(update={"phases": phases}), images)


def test_bad_images_are_clear_errors(pair):
    task, images, _ = pair
    with pytest.raises(ValueError, match="'left' and 'right'"):
        select(task, {"left": images["left"]})
    with pytest.raises(ValueError, match="uint8"):
        select(task, {"left": images["left"].astype(float), "right": images["right"]})
