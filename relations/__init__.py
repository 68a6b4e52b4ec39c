"""The relations DSL: untrusted relation strings -> linear image-space constraints.

Pipeline (each stage a pure function)::

    text --normalize--> text' --tokenize--> tokens --parse_tokens--> AST --compile_ast--> Compiled

Public API: :func:`parse` (text -> :class:`~relations.ast.Relation`),
:func:`compile` (text -> :class:`Compiled`), :class:`RelationError`.

Example::

    >>> import relations
    >>> c = relations.compile("|u_peg - u_hole| < lateral and v_peg < v_hole - 100",
    ...                       params={"lateral": 50})
    >>> c.A.shape, c.views
    ((6, 8), ('left', 'right', 'left', 'right', 'left', 'right'))

Rows are ``A @ s <= b`` and ``Aeq @ s == beq`` with ``s`` in :data:`COLUMNS` order.
Nothing in the input is ever evaluated or executed.
"""

from relations import ast
from relations.compiled import Compiled, Residuals, Row
from relations.compiler import MAX_ABS_TERMS, compile, compile_ast
from relations.errors import REASONS, RelationError
from relations.names import COLUMNS, QUANTITIES, VARIABLES, VIEWS
from relations.normalize import normalize
from relations.parser import MAX_DEPTH, MAX_LENGTH, parse, parse_tokens
from relations.tokens import tokenize

__all__ = [
    "COLUMNS",
    "MAX_ABS_TERMS",
    "MAX_DEPTH",
    "MAX_LENGTH",
    "QUANTITIES",
    "REASONS",
    "VARIABLES",
    "VIEWS",
    "Compiled",
    "RelationError",
    "Residuals",
    "Row",
    "ast",
    "compile",
    "compile_ast",
    "normalize",
    "parse",
    "parse_tokens",
    "tokenize",
]
