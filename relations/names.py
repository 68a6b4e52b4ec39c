"""Variable names of the DSL and the fixed column order of compiled rows.

Quantities: ``u_peg v_peg u_hole v_hole`` (pixels, ``u`` right, ``v`` down).
A name may carry a view suffix (``_l``/``_left``, ``_r``/``_right``); a name
without a suffix stands for that quantity in *both* views.

Columns (the order of ``Compiled.A``'s columns, i.e. of the state vector ``s``)::

    0 u_peg_l  1 v_peg_l  2 u_hole_l  3 v_hole_l
    4 u_peg_r  5 v_peg_r  6 u_hole_r  7 v_hole_r
"""

from __future__ import annotations

from typing import Final, Literal

View = Literal["left", "right"]

#: the four image quantities, in column order within one view
QUANTITIES: Final = ("u_peg", "v_peg", "u_hole", "v_hole")
#: the two views, in column order
VIEWS: Final[tuple[str, str]] = ("left", "right")
#: the documented, fixed column order of every compiled matrix
COLUMNS: Final = tuple(f"{q}_{v[0]}" for v in VIEWS for q in QUANTITIES)
N_COLUMNS: Final = len(COLUMNS)
#: the peg's columns (u_peg, v_peg of each view) and the hole's, in column order
PEG_COLUMNS: Final = tuple(i for i, c in enumerate(COLUMNS) if c.startswith(("u_peg", "v_peg")))
HOLE_COLUMNS: Final = tuple(i for i, c in enumerate(COLUMNS) if c.startswith(("u_hole", "v_hole")))

_SUFFIX: Final[dict[str, View]] = {"l": "left", "left": "left", "r": "right", "right": "right"}

#: every variable name the DSL accepts, mapped to (quantity, view or None = both views)
VARIABLES: Final[dict[str, tuple[str, View | None]]] = {
    **{q: (q, None) for q in QUANTITIES},
    **{f"{q}_{s}": (q, v) for q in QUANTITIES for s, v in _SUFFIX.items()},
}


def column_index(quantity: str, view: str) -> int:
    """Index of ``quantity`` in ``view`` in :data:`COLUMNS`."""
    return VIEWS.index(view) * len(QUANTITIES) + QUANTITIES.index(quantity)


def view_columns(view: str) -> slice:
    """The slice of :data:`COLUMNS` holding ``view``'s four quantities."""
    i = VIEWS.index(view) * len(QUANTITIES)
    return slice(i, i + len(QUANTITIES))


def peg_columns(view: str) -> slice:
    """The slice of :data:`COLUMNS` holding ``view``'s ``u_peg, v_peg``."""
    i = VIEWS.index(view) * len(QUANTITIES)
    return slice(i, i + 2)


def allowed_names_text() -> str:
    """Human-readable list of allowed variable names (for error messages)."""
    return ", ".join(QUANTITIES) + " (optionally suffixed _l/_left or _r/_right)"
