"""one_step_init: the same frozen dataclass, made in one step."""

import dataclasses
from functools import cached_property

import pytest

from qpservo.qp.frozen import one_step_init


@one_step_init
@dataclasses.dataclass(frozen=True)
class Rec:
    a: int
    b: str = "x"
    c: list = dataclasses.field(default_factory=list)

    def __post_init__(self):
        if self.a < 0:
            raise ValueError("a must be >= 0")

    @cached_property
    def twice(self) -> int:
        return 2 * self.a


def test_one_step_init_keeps_the_dataclass_contract():
    r = Rec(1)
    assert (r.a, r.b, r.c) == (1, "x", []) and r == Rec(1, "x", [])
    assert Rec(2, b="y").b == "y" and Rec(1).c is not Rec(1).c  # a new default each time
    assert repr(r) == "Rec(a=1, b='x', c=[])" and r.twice == 2
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.a = 3  # type: ignore[misc]
    with pytest.raises(ValueError, match="a must be"):
        Rec(-1)
    with pytest.raises(TypeError):
        Rec()  # type: ignore[call-arg]
    with pytest.raises(TypeError, match="frozen"):
        one_step_init(dataclasses.dataclass(type("Open", (), {"__annotations__": {"x": int}})))
