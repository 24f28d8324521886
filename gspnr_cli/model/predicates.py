"""Marking predicates: ``P1_InspectorHigh and r.Required_P1``, ``sum(*Low*) >= 1``.

A predicate is a condition on a marking, evaluated for many markings at once with numpy
(``simulate --until``, the ``when:`` of handcrafted rule files). Syntax (``docs/rules.md``):

- ``expr OP expr`` with ``OP`` one of ``< <= == != >= >``; each side is a sum of terms joined
  by ``+``; a term is a place name, ``sum(PATTERN, ...)`` (the tokens of all places matching
  the glob patterns), an integer, or a parenthesized sum. Comparisons do not chain.
- a sum on its own (``PLACE``, ``A + B``, ``sum(*Low*)``) means ``... >= 1``;
- ``not``, ``and``, ``or`` (in that order of precedence, loosest last) and parentheses.

Names: any run of characters other than white space and ``( ) < > = ! + , " '``, so
``r.Required_P1``, ``NavigatingL1-L2`` and ``InspectorNav_Center_P1_High`` are names as written
(there is no minus operator: ``-`` is part of a name). A word made only of digits is an
integer. Names with other characters, or the words ``and``, ``or``, ``not``, are quoted:
``"my place" >= 2``. Glob patterns (``*``, ``?``, ``[...]``) are allowed inside ``sum(...)``
only; a pattern must match at least one place.
"""

from __future__ import annotations

import fnmatch
import re
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from gspnr_cli.errors import ParameterError, literal
from gspnr_cli.model.names import did_you_mean

__all__ = ["Predicate", "PredicateError", "parse_predicate", "OPERATORS"]

OPERATORS: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    "<": np.less, "<=": np.less_equal, "==": np.equal,
    "!=": np.not_equal, ">=": np.greater_equal, ">": np.greater,
}
KEYWORDS = ("and", "or", "not")
_GLOB = re.compile(r"[*?\[]")
_TOKEN = re.compile(r"""
    (?P<space>\s+)
  | (?P<op><=|>=|==|!=|<|>)
  | (?P<punct>[()+,])
  | (?P<quoted>"[^"]*"|'[^']*')
  | (?P<word>[^\s()<>=!+,"']+)
  | (?P<bad>.)
""", re.VERBOSE)


class PredicateError(ParameterError):
    """A predicate that does not parse or names unknown places.

    ``what`` is the parameter (or file key) that holds the text: the message reads
    ``until 'x >': ...``, and :meth:`as_options` (the command line) ``--until 'x >': ...``.
    ``column`` is the 1-based column of the problem inside the predicate text (``None`` when
    the problem is the whole text, e.g. an empty predicate); ``problem`` is the message
    without the ``what '<text>':`` prefix, for callers that locate the text in a file.
    """

    def __init__(self, what: str, text: str, problem: str, column: int | None):
        where = f" at column {column}" if column is not None else ""
        super().__init__("{} " + literal(f"'{text}': {problem}{where}"), what)
        self.problem = problem
        self.column = column
        self.text = text


@dataclass(frozen=True)
class _Tok:
    kind: str  # op, punct, name, int, kw, end
    text: str
    col: int  # 1-based


# ---------------------------------------------------------------- evaluation nodes
# Numeric nodes return int64 arrays (N,), boolean nodes bool arrays (N,).

@dataclass(frozen=True)
class _Sum:
    columns: tuple[int, ...]  # place indices, with repetition (P + P counts twice)
    constant: int = 0

    def eval(self, m: np.ndarray) -> np.ndarray:
        if not self.columns:
            return np.full(m.shape[0], self.constant, dtype=np.int64)
        out = m[:, np.asarray(self.columns, dtype=np.intp)].sum(axis=1, dtype=np.int64)
        return out + self.constant if self.constant else out

    def __add__(self, other: "_Sum") -> "_Sum":
        return _Sum(self.columns + other.columns, self.constant + other.constant)


@dataclass(frozen=True)
class _Cmp:
    left: _Sum
    op: str
    right: _Sum

    def eval(self, m: np.ndarray) -> np.ndarray:
        return OPERATORS[self.op](self.left.eval(m), self.right.eval(m))


@dataclass(frozen=True)
class _Not:
    arg: object

    def eval(self, m: np.ndarray) -> np.ndarray:
        return ~self.arg.eval(m)  # type: ignore[attr-defined]


@dataclass(frozen=True)
class _All:  # and
    args: tuple

    def eval(self, m: np.ndarray) -> np.ndarray:
        out = self.args[0].eval(m)
        for a in self.args[1:]:
            out &= a.eval(m)
        return out


@dataclass(frozen=True)
class _Any:  # or
    args: tuple

    def eval(self, m: np.ndarray) -> np.ndarray:
        out = self.args[0].eval(m)
        for a in self.args[1:]:
            out |= a.eval(m)
        return out


@dataclass(frozen=True, eq=False)
class Predicate:
    """A parsed marking predicate over the places it was parsed against."""

    text: str
    places: tuple[str, ...]
    _root: object = field(repr=False)

    def holds(self, markings: np.ndarray) -> np.ndarray:
        """``bool`` per marking of ``markings`` (N, P); a 0-d bool array for one marking (P,)."""
        m = np.asarray(markings)
        if m.ndim == 1:
            return self._root.eval(m[None, :]).reshape(())  # type: ignore[attr-defined]
        if m.ndim != 2 or m.shape[1] != len(self.places):
            raise ValueError(f"markings of {len(self.places)} places expected, got shape {m.shape}")
        return self._root.eval(m)  # type: ignore[attr-defined]

    @property
    def used_places(self) -> tuple[int, ...]:
        """Indices of the places the predicate reads, sorted."""
        out: set[int] = set()

        def visit(node: object) -> None:
            if isinstance(node, _Sum):
                out.update(node.columns)
            elif isinstance(node, _Cmp):
                visit(node.left); visit(node.right)
            elif isinstance(node, _Not):
                visit(node.arg)
            elif isinstance(node, (_All, _Any)):
                for a in node.args:
                    visit(a)
        visit(self._root)
        return tuple(sorted(out))


def parse_predicate(text: str, places: tuple[str, ...], what: str = "until") -> Predicate:
    """Parse ``text`` against the place names ``places``; ``what`` names the parameter (or the
    file key) that holds it in the messages of :class:`PredicateError`, which it raises."""
    parser = _Parser(text, tuple(places), what)
    return Predicate(text, tuple(places), parser.parse())


# ---------------------------------------------------------------- parser

class _Parser:
    def __init__(self, text: str, places: tuple[str, ...], what: str):
        self.text, self.places, self.what = text, places, what
        self.index = {p: i for i, p in enumerate(places)}
        self.toks = self._tokenize()
        self.pos = 0

    def fail(self, problem: str, col: int | None) -> PredicateError:
        return PredicateError(self.what, self.text, problem, col)

    def _tokenize(self) -> list[_Tok]:
        out: list[_Tok] = []
        for mt in _TOKEN.finditer(self.text):
            kind, s, col = mt.lastgroup, mt.group(), mt.start() + 1
            if kind == "space":
                continue
            if kind == "bad":
                hint = " (use == to compare)" if s == "=" else " (use != or not)" if s == "!" else ""
                raise self.fail(f"unexpected '{s}'{hint}", col)
            if kind == "quoted":
                out.append(_Tok("name", s[1:-1], col))
            elif kind == "word":
                if s.isdigit():
                    out.append(_Tok("int", s, col))
                elif s in KEYWORDS:
                    out.append(_Tok("kw", s, col))
                else:
                    out.append(_Tok("name", s, col))
            else:
                out.append(_Tok(kind, s, col))  # op, punct
        out.append(_Tok("end", "", len(self.text) + 1))
        return out

    # token helpers
    def peek(self, k: int = 0) -> _Tok:
        return self.toks[min(self.pos + k, len(self.toks) - 1)]

    def take(self) -> _Tok:
        t = self.toks[self.pos]
        self.pos = min(self.pos + 1, len(self.toks) - 1)
        return t

    @staticmethod
    def describe(t: _Tok) -> str:
        return "the end" if t.kind == "end" else f"'{t.text}'"

    # grammar
    def parse(self) -> object:
        if self.peek().kind == "end":
            raise self.fail("empty predicate", None)
        node = self.disjunction()
        t = self.peek()
        if t.kind != "end":
            raise self.fail(f"unexpected {self.describe(t)}", t.col)
        return self.boolean(node, self.toks[0].col)

    def as_bool(self, node: object) -> object:
        """A sum used as a condition means ``sum >= 1``; a lone integer is an error."""
        if isinstance(node, _Sum):
            return _Cmp(node, ">=", _Sum((), 1))
        return node

    def disjunction(self) -> object:
        return self.chain("or", self.conjunction, _Any)

    def conjunction(self) -> object:
        return self.chain("and", self.negation, _All)

    def chain(self, word: str, operand: Callable[[], object], make: type) -> object:
        cols = [self.peek().col]
        args = [operand()]
        while self.peek().kind == "kw" and self.peek().text == word:
            self.take()
            cols.append(self.peek().col)
            args.append(operand())
        if len(args) == 1:
            return args[0]
        return make(tuple(self.boolean(a, c) for a, c in zip(args, cols)))

    def boolean(self, node: object, col: int) -> object:
        if isinstance(node, _Sum) and not node.columns:
            raise self.fail("a number is not a condition (compare it: PLACE >= 1)", col)
        return self.as_bool(node)

    def negation(self) -> object:
        t = self.peek()
        if t.kind == "kw" and t.text == "not":
            self.take()
            col = self.peek().col
            return _Not(self.boolean(self.negation(), col))
        return self.comparison()

    def comparison(self) -> object:
        t0 = self.peek()
        left = self.addition()
        t = self.peek()
        if t.kind != "op":
            return left
        if not isinstance(left, _Sum):
            raise self.fail(f"'{t.text}' compares token counts, not conditions", t.col)
        self.take()
        r0 = self.peek()
        right = self.addition()
        if not isinstance(right, _Sum):
            raise self.fail(f"'{t.text}' compares token counts, not conditions", r0.col)
        nxt = self.peek()
        if nxt.kind == "op":
            raise self.fail("comparisons do not chain (use 'and')", nxt.col)
        if not left.columns and not right.columns:
            raise self.fail("a comparison of two numbers names no place", t0.col)
        return _Cmp(left, t.text, right)

    def addition(self) -> object:
        node = self.term()
        while self.peek().kind == "punct" and self.peek().text == "+":
            plus = self.take()
            t = self.peek()
            rhs = self.term()
            if not isinstance(node, _Sum):
                raise self.fail("'+' adds token counts, not conditions", plus.col)
            if not isinstance(rhs, _Sum):
                raise self.fail("'+' adds token counts, not conditions", t.col)
            node = node + rhs
        return node

    def term(self) -> object:
        t = self.peek()
        if t.kind == "punct" and t.text == "(":
            self.take()
            inner = self.disjunction()
            self.close(t)
            return inner
        if t.kind == "int":
            self.take()
            return _Sum((), int(t.text))
        if t.kind == "name":
            self.take()
            if t.text == "sum" and self.peek().kind == "punct" and self.peek().text == "(":
                return self.sum_call()
            return _Sum((self.place(t),))
        if t.kind == "end":
            raise self.fail("expected a place, a number or '(', found the end", t.col)
        raise self.fail(f"expected a place, a number or '(', found '{t.text}'", t.col)

    def close(self, opening: _Tok) -> None:
        t = self.peek()
        if t.kind == "punct" and t.text == ")":
            self.take()
            return
        if t.kind == "end":
            raise self.fail("'(' is not closed", opening.col)
        raise self.fail(f"expected ')', found '{t.text}'", t.col)

    def sum_call(self) -> _Sum:
        opening = self.take()  # '('
        cols: list[int] = []
        while True:
            t = self.peek()
            if t.kind not in ("name", "int"):
                raise self.fail(f"expected a place pattern, found {self.describe(t)}", t.col)
            self.take()
            cols.extend(self.matching(t))
            t = self.peek()
            if t.kind == "punct" and t.text == ",":
                self.take()
                continue
            self.close(opening)
            return _Sum(tuple(cols))

    def matching(self, t: _Tok) -> list[int]:
        if not _GLOB.search(t.text):
            return [self.place(t)]
        rx = re.compile(fnmatch.translate(t.text))
        hits = [i for i, p in enumerate(self.places) if rx.match(p)]
        if not hits:
            raise self.fail(f"pattern '{t.text}' matches no place", t.col)
        return hits

    def place(self, t: _Tok) -> int:
        i = self.index.get(t.text)
        if i is not None:
            return i
        if _GLOB.search(t.text):
            raise self.fail(f"'{t.text}' is a pattern: write sum({t.text})", t.col)
        hint = did_you_mean(t.text, self.places)
        raise self.fail(f"unknown place '{t.text}'{hint}", t.col)
