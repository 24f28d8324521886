"""Marking predicates against a plain Python evaluator, plus error messages."""

from __future__ import annotations

import fnmatch
import operator

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gspnr_cli.errors import GspnrError
from gspnr_cli.model.predicates import PredicateError, parse_predicate

PLACES = ("r.Required_P1", "NavigatingL1-L2", "InspectorNav_Center_P1_High", "P1_InspectorLow",
          "P2_InspectorLow", "Center_Charger", "and", "x")
PY_OPS = {"<": operator.lt, "<=": operator.le, "==": operator.eq, "!=": operator.ne,
          ">=": operator.ge, ">": operator.gt}

# ------------------------------------------------------------ a reference evaluator
# Expressions are generated as trees, rendered to text, and evaluated on plain dicts.


def name_text(p: str) -> str:
    return f'"{p}"' if p in ("and", "or", "not") else p


def render(e) -> str:
    tag = e[0]
    if tag == "place":
        return name_text(e[1])
    if tag == "int":
        return str(e[1])
    if tag == "sum":
        return "sum(" + ", ".join(e[1]) + ")"
    if tag == "add":
        return " + ".join(render(x) for x in e[1])
    if tag == "paren":
        return "(" + render(e[1]) + ")"
    if tag == "cmp":
        return f"{render(e[1])} {e[2]} {render(e[3])}"
    if tag == "bare":
        return render(e[1])
    if tag == "not":
        inner = render(e[1])
        return f"not ({inner})" if e[1][0] in ("and", "or") else "not " + inner
    if tag in ("and", "or"):
        return f" {tag} ".join("(" + render(x) + ")" for x in e[1])
    raise AssertionError(tag)


def value(e, m: dict[str, int]) -> int:
    tag = e[0]
    if tag == "place":
        return m[e[1]]
    if tag == "int":
        return e[1]
    if tag == "sum":
        total = 0
        for pat in e[1]:
            total += sum(v for p, v in m.items() if fnmatch.fnmatchcase(p, pat)) if "*" in pat else m[pat]
        return total
    if tag == "add":
        return sum(value(x, m) for x in e[1])
    if tag == "paren":
        return value(e[1], m)
    raise AssertionError(tag)


def truth(e, m: dict[str, int]) -> bool:
    tag = e[0]
    if tag == "cmp":
        return PY_OPS[e[2]](value(e[1], m), value(e[3], m))
    if tag == "bare":
        return value(e[1], m) >= 1
    if tag == "not":
        return not truth(e[1], m)
    if tag == "and":
        return all(truth(x, m) for x in e[1])
    if tag == "or":
        return any(truth(x, m) for x in e[1])
    raise AssertionError(tag)


place = st.sampled_from(PLACES).map(lambda p: ("place", p))
pattern = st.sampled_from(["*Low*", "*P1*", "r.*", "Center_Charger", "*"])
count_leaf = st.one_of(place, st.builds(lambda ps: ("sum", ps), st.lists(pattern, min_size=1, max_size=3)))
count = st.one_of(
    count_leaf,
    st.builds(lambda x, xs: ("add", [x] + xs), count_leaf,  # a sum names at least one place
              st.lists(st.one_of(count_leaf, st.integers(0, 3).map(lambda i: ("int", i))), min_size=1, max_size=2)),
    count_leaf.map(lambda x: ("paren", x)),
)
atom = st.one_of(
    st.builds(lambda l, op, r: ("cmp", l, op, r), count, st.sampled_from(sorted(PY_OPS)),
              st.one_of(count, st.integers(0, 4).map(lambda i: ("int", i)))),
    count_leaf.map(lambda x: ("bare", x)),
)
cond = st.recursive(atom, lambda sub: st.one_of(
    sub.map(lambda x: ("not", x)),
    st.builds(lambda xs: ("and", xs), st.lists(sub, min_size=2, max_size=3)),
    st.builds(lambda xs: ("or", xs), st.lists(sub, min_size=2, max_size=3)),
), max_leaves=8)


@settings(max_examples=300, deadline=None)
@given(cond, st.lists(st.lists(st.integers(0, 3), min_size=len(PLACES), max_size=len(PLACES)),
                      min_size=1, max_size=6))
def test_matches_python_evaluator(expr, rows):
    text = render(expr)
    pred = parse_predicate(text, PLACES)
    M = np.array(rows, dtype=np.uint8)
    got = pred.holds(M)
    assert got.dtype == bool and got.shape == (len(rows),)
    want = [truth(expr, dict(zip(PLACES, r))) for r in rows]
    assert got.tolist() == want, text
    # one marking at a time: a 0-d array
    single = pred.holds(M[0])
    assert single.shape == () and bool(single) == want[0]


@pytest.mark.parametrize("text, rows, want", [
    ("r.Required_P1", [[1, 0, 0, 0, 0, 0, 0, 0], [0] * 8], [True, False]),
    ("NavigatingL1-L2 >= 2", [[0, 2, 0, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0, 0, 0]], [True, False]),
    ("P1_InspectorLow+P2_InspectorLow>=2", [[0, 0, 0, 1, 1, 0, 0, 0], [0, 0, 0, 1, 0, 0, 0, 0]], [True, False]),
    ("not x or x", [[0] * 8, [0, 0, 0, 0, 0, 0, 0, 5]], [True, True]),
    ("x and not x", [[0] * 8, [0, 0, 0, 0, 0, 0, 0, 5]], [False, False]),
    ("sum(*Low*) == 2", [[0, 0, 0, 2, 0, 0, 0, 0], [0, 0, 0, 1, 1, 0, 0, 0], [0, 0, 0, 1, 0, 0, 0, 0]],
     [True, True, False]),
    ("x or r.Required_P1 and Center_Charger", [[0, 0, 0, 0, 0, 0, 0, 1], [1, 0, 0, 0, 0, 0, 0, 0]],
     [True, False]),  # and binds tighter than or
    ("not x and r.Required_P1", [[1, 0, 0, 0, 0, 0, 0, 1], [1, 0, 0, 0, 0, 0, 0, 0]],
     [False, True]),  # not binds tighter than and
    ("'and' > x", [[0, 0, 0, 0, 0, 0, 2, 1], [0, 0, 0, 0, 0, 0, 1, 1]], [True, False]),
    ("2 <= x + x", [[0, 0, 0, 0, 0, 0, 0, 1], [0] * 8], [True, False]),  # a place twice counts twice
])
def test_hand_checked(text, rows, want):
    assert parse_predicate(text, PLACES).holds(np.array(rows)).tolist() == want


@pytest.mark.parametrize("text, problem, column", [
    ("y >= 1", "unknown place 'y'", 1),
    ("r.Required_p1", "unknown place 'r.Required_p1' (did you mean 'r.Required_P1'?)", 1),
    ("x = 1", "unexpected '=' (use == to compare)", 3),
    ("x => 1", "unexpected '=' (use == to compare)", 3),
    ("x >= 1 >= 0", "comparisons do not chain (use 'and')", 8),
    ("(x >= 1", "'(' is not closed", 1),
    ("x >=", "expected a place, a number or '(', found the end", 5),
    ("x y", "unexpected 'y'", 3),
    ("3", "a number is not a condition (compare it: PLACE >= 1)", 1),
    ("x and 2", "a number is not a condition (compare it: PLACE >= 1)", 7),
    ("1 < 2", "a comparison of two numbers names no place", 1),
    ("*Low* >= 1", "'*Low*' is a pattern: write sum(*Low*)", 1),
    ("sum(*Zz*)", "pattern '*Zz*' matches no place", 5),
    ("(x > 1) + 1 > 0", "'+' adds token counts, not conditions", 9),
    ("(x > 1) > 0", "'>' compares token counts, not conditions", 9),
    ("x - 1 >= 0", "unexpected '-'", 3),  # no minus operator
    ("x-1 >= 0", "unknown place 'x-1'", 1),  # '-' belongs to the name
])
def test_errors(text, problem, column):
    with pytest.raises(PredicateError) as info:
        parse_predicate(text, PLACES)
    e = info.value
    assert isinstance(e, GspnrError)
    assert (e.problem, e.column) == (problem, column)
    assert str(e) == f"until '{text}': {problem} at column {column}"  # the library names the parameter
    assert e.as_options() == f"--until '{text}': {problem} at column {column}"  # the command line, its option
    assert "\n" not in str(e)


def test_empty_and_minus_inside_names():
    with pytest.raises(PredicateError, match=r"^until '': empty predicate$"):
        parse_predicate("", PLACES)
    with pytest.raises(PredicateError, match=r"^when '': empty predicate$"):  # a rules file's key
        parse_predicate("", PLACES, "when")
    # a '-' is part of the name, never an operator
    p = parse_predicate("NavigatingL1-L2", PLACES)
    assert p.used_places == (PLACES.index("NavigatingL1-L2"),)


def test_option_message_stays_one_line():
    """A newline inside the text is a space in both forms, as every one-line error has it."""
    with pytest.raises(PredicateError) as info:
        parse_predicate("x >= 1\n+", PLACES)
    e = info.value
    assert str(e) == "until 'x >= 1 +': expected a place, a number or '(', found the end at column 9"
    assert e.as_options() == "--" + str(e)


def test_shape_check():
    p = parse_predicate("x", PLACES)
    with pytest.raises(ValueError):
        p.holds(np.zeros((2, 3)))
