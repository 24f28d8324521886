"""The GSPNR: an immutable net of numpy arrays, the contract every later stage reads.

Places and transitions are kept sorted by name, so indices are canonical: two files that
describe the same net give the same arrays and the same :attr:`Net.net_id`. Semantics of
every field: ``docs/semantics.md``.
"""

from __future__ import annotations

import functools
import gc
import hashlib
import json
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Iterable, Mapping

import numpy as np
import scipy.sparse as sp

from gspnr_cli.errors import GspnrError

__all__ = ["ACTION", "ArcDef", "FORMAT", "INFINITE", "KIND_NAMES", "Net", "PlaceDef", "RANDOM", "RESOURCE", "ROBOT",
           "ROLE_NAMES", "TIMED", "TransitionDef", "build_net", "gc_paused", "marking_text", "with_provenance"]

FORMAT = "gspnr-net/1"

ROBOT, RESOURCE = 0, 1
ROLE_NAMES = ("robot", "resource")
ACTION, RANDOM, TIMED = 0, 1, 2
KIND_NAMES = ("action", "random", "timed")
INFINITE = 0  # `servers` value meaning infinite servers


@dataclass(frozen=True)
class PlaceDef:
    name: str
    tokens: int = 0
    role: str = "robot"
    robot_class: str | None = "robot"  # None for resources


@dataclass(frozen=True)
class TransitionDef:
    name: str
    kind: str
    rate: float | None = None  # timed only
    weight: float | None = None  # random only
    servers: int = INFINITE  # timed only; 0 = infinite
    priority: int | None = None  # immediate only (default 1)


@dataclass(frozen=True)
class ArcDef:
    place: str
    transition: str
    direction: str  # "in" | "out" | "inhibitor"
    weight: int = 1


def gc_paused(fn):
    """Run ``fn`` with the cyclic garbage collector paused (and restored after, also on errors).

    Composing and writing a large net allocates hundreds of thousands of small acyclic objects
    (definitions, name tuples, records); the collector's repeated passes over them cost 20-30%
    of the time and grow faster than the net. Reference counting still frees everything.
    """
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if not gc.isenabled():
            return fn(*args, **kwargs)
        gc.disable()
        try:
            return fn(*args, **kwargs)
        finally:
            gc.enable()
    return wrapper


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _frozen_csr(m: sp.csr_matrix) -> sp.csr_matrix:
    for arr in (m.data, m.indices, m.indptr):
        arr.setflags(write=False)
    return m


@dataclass(frozen=True, eq=False)
class Net:
    """A validated GSPNR: places, transitions, arcs and rewards as read-only numpy arrays.

    Immutable (a frozen dataclass; every array and sparse matrix is read-only), built by
    :func:`build_net` (or :func:`gspnr_cli.io.load_net` from a file). Places and transitions
    are sorted by name, so indices are canonical and :attr:`net_id` identifies the net itself:
    the same net from any file has the same id. Semantics of every field:
    ``docs/semantics.md``. Arrays below are over P places and T transitions.

    Attributes
    ----------
    places, transitions : tuple of str
        The names, sorted; :attr:`place_index` and :attr:`transition_index` map them back.
    initial : ndarray of int, shape (P,)
        The initial marking.
    role : ndarray of uint8, shape (P,)
        ROBOT or RESOURCE.
    place_class : tuple of str, length P
        Robot class name ('' for resources).
    kind : ndarray of uint8, shape (T,)
        ACTION, RANDOM or TIMED (ACTION and RANDOM transitions are immediate).
    rate : ndarray of float, shape (T,)
        Firing rate (timed, else nan).
    weight : ndarray of float, shape (T,)
        Weight among the enabled random transitions (random, else nan).
    servers : ndarray of int, shape (T,)
        Servers (timed, 0 = infinite).
    priority : ndarray of int, shape (T,)
        Priority (immediate, default 1; 0 for timed).
    pre, post, inhibit : scipy.sparse.csr_matrix, shape (T, P)
        Sparse T x P integer matrices of arc weights (input, output, inhibitor arcs).
    place_reward : ndarray of float, shape (P,)
        Earned per unit of time while the place holds >= 1 token.
    place_reward_per_token : ndarray of float, shape (P,)
        Earned per unit of time per token.
    transition_reward : ndarray of float, shape (T,)
        Earned per firing.
    name : str
        The net's name (not part of :attr:`net_id`).
    provenance : mapping
        Where the net came from (tool, source files with their sha256, template origins; not
        part of :attr:`net_id`).

    Example
    -------
    >>> from gspnr_cli import load_net
    >>> net = load_net("models/navigation.yaml")
    >>> t = net.transition_index["ArrivedL1-L3"]
    >>> KIND_NAMES[net.kind[t]], float(net.rate[t]), net.pre.shape
    ('timed', 0.1, (8, 7))
    >>> net.marking_str(net.incidence[t].toarray()[0])  # -1 NavigatingL1-L3, +1 L3
    'L3=1, NavigatingL1-L3=-1'
    """

    places: tuple[str, ...]
    initial: np.ndarray
    role: np.ndarray
    place_class: tuple[str, ...]
    transitions: tuple[str, ...]
    kind: np.ndarray
    rate: np.ndarray
    weight: np.ndarray
    servers: np.ndarray
    priority: np.ndarray
    pre: sp.csr_matrix
    post: sp.csr_matrix
    inhibit: sp.csr_matrix
    place_reward: np.ndarray
    place_reward_per_token: np.ndarray
    transition_reward: np.ndarray
    name: str = ""
    provenance: Mapping[str, Any] = field(default_factory=dict)

    @property
    def n_places(self) -> int:
        return len(self.places)

    @property
    def n_transitions(self) -> int:
        return len(self.transitions)

    @cached_property
    def place_index(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.places)}

    @cached_property
    def transition_index(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.transitions)}

    @cached_property
    def incidence(self) -> sp.csr_matrix:
        """``post - pre``: the marking change of each transition (T x P)."""
        return _frozen_csr((self.post - self.pre).tocsr())

    @cached_property
    def robot_classes(self) -> dict[str, list[int]]:
        """Robot class -> indices of its places, classes sorted by name."""
        out: dict[str, list[int]] = {}
        role = self.role.tolist()
        for i, c in enumerate(self.place_class):
            if role[i] == ROBOT:
                out.setdefault(c, []).append(i)
        return dict(sorted(out.items()))

    def _arc_rows(self) -> list[tuple[str, str, str, int]]:
        """``(place, transition, direction, weight)`` of all arcs, in :meth:`arcs` order."""
        mats = (("in", self.pre), ("out", self.post), ("inhibitor", self.inhibit))
        shape = (self.n_transitions, self.n_places)
        if not all(m.format == "csr" and m.shape == shape and m.has_canonical_format for _, m in mats):
            return self._arc_rows_sorted()
        # canonical CSR (what build_net makes): rows are transitions in order, columns sorted
        # places without duplicates, so walking row by row and in, out, inhibitor is the order
        places, out = self.places, []
        rows = [(d, m.indptr.tolist(), m.indices.tolist(), m.data.tolist()) for d, m in mats]
        for t, tname in enumerate(self.transitions):
            for d, ptr, idx, val in rows:
                for k in range(ptr[t], ptr[t + 1]):
                    out.append((places[idx[k]], tname, d, int(val[k])))
        return out

    def _arc_rows_sorted(self) -> list[tuple[str, str, str, int]]:
        out: list[tuple[str, str, str, int]] = []
        for direction, m in (("in", self.pre), ("out", self.post), ("inhibitor", self.inhibit)):
            coo = m.tocoo()
            for t, p, w in zip(coo.row.tolist(), coo.col.tolist(), coo.data.tolist()):
                out.append((self.places[p], self.transitions[t], direction, int(w)))
        order = {"in": 0, "out": 1, "inhibitor": 2}
        out.sort(key=lambda a: (self.transition_index[a[1]], order[a[2]], self.place_index[a[0]]))
        return out

    def arcs(self) -> list[ArcDef]:
        """All arcs, sorted by transition, direction (in, out, inhibitor), place."""
        return [ArcDef(p, t, d, w) for p, t, d, w in self._arc_rows()]

    def canonical(self) -> dict[str, Any]:
        """The net as plain data, without name or provenance: what :attr:`net_id` hashes."""
        # plain Python lists: indexing numpy arrays element by element is slow on large nets
        role, initial, place_class = self.role.tolist(), self.initial.tolist(), self.place_class
        places = []
        for i, n in enumerate(self.places):
            d: dict[str, Any] = {"name": n, "role": ROLE_NAMES[role[i]], "tokens": int(initial[i])}
            if role[i] == ROBOT:
                d["class"] = place_class[i]
            places.append(d)
        kind, rate, servers = self.kind.tolist(), self.rate.tolist(), self.servers.tolist()
        priority, weight = self.priority.tolist(), self.weight.tolist()
        transitions = []
        for j, n in enumerate(self.transitions):
            k = kind[j]
            d = {"name": n, "kind": KIND_NAMES[k]}
            if k == TIMED:
                d["rate"] = float(rate[j])
                d["servers"] = "infinite" if servers[j] == INFINITE else int(servers[j])
            else:
                d["priority"] = int(priority[j])
                if k == RANDOM:
                    d["weight"] = float(weight[j])
            transitions.append(d)
        arcs = [{"place": p, "transition": t, "direction": d, "weight": w} for p, t, d, w in self._arc_rows()]
        place_rewards = []
        pr, prt = self.place_reward.tolist(), self.place_reward_per_token.tolist()
        for i, n in enumerate(self.places):
            if pr[i] != 0:
                place_rewards.append({"place": n, "value": float(pr[i]), "per_token": False})
            if prt[i] != 0:
                place_rewards.append({"place": n, "value": float(prt[i]), "per_token": True})
        tr = self.transition_reward.tolist()
        transition_rewards = [{"transition": n, "value": float(tr[j])}
                              for j, n in enumerate(self.transitions) if tr[j] != 0]
        return {
            "places": places,
            "transitions": transitions,
            "arcs": arcs,
            "rewards": {"places": place_rewards, "transitions": transition_rewards},
            "initial_marking": {n: int(initial[i]) for i, n in enumerate(self.places) if initial[i] != 0},
            "classes": {c: {"places": [self.places[i] for i in idx],
                            "tokens": int(sum(initial[i] for i in idx))}
                        for c, idx in self.robot_classes.items()},
        }

    @cached_property
    def net_id(self) -> str:
        """sha256 of the canonical net (names, kinds, rates, arcs, rewards, initial marking)."""
        return _canonical_id(self.canonical())

    def canonical_with_id(self) -> tuple[dict[str, Any], str]:
        """:meth:`canonical` and :attr:`net_id`, building the canonical data only once."""
        data = self.canonical()
        if "net_id" not in self.__dict__:  # fill the cached_property from the same data
            self.__dict__["net_id"] = _canonical_id(data)
        return data, self.net_id

    def marking_str(self, marking: Iterable[int]) -> str:
        """``L1=1, NavigatingL1-L2=1``: the marked places of a marking, in net order."""
        return marking_text(self.places, marking)


def marking_text(places: tuple[str, ...], marking: Iterable[int]) -> str:
    """``L1=1, NavigatingL1-L2=1``: the marked places of a marking, in place order."""
    return ", ".join(f"{p}={int(v)}" for p, v in zip(places, marking) if v)


def _canonical_id(data: dict[str, Any]) -> str:
    blob = json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return "sha256:" + hashlib.sha256(blob.encode("utf-8")).hexdigest()


def build_net(places: Iterable[PlaceDef], transitions: Iterable[TransitionDef], arcs: Iterable[ArcDef],
              place_rewards: Mapping[str, float] | None = None,
              place_rewards_per_token: Mapping[str, float] | None = None,
              transition_rewards: Mapping[str, float] | None = None,
              name: str = "", provenance: Mapping[str, Any] | None = None) -> Net:
    """Assemble a :class:`Net` from element definitions, sorting everything by name.

    The definitions must already be consistent (unique names, arcs to existing elements);
    :mod:`gspnr_cli.model.compose` and :mod:`gspnr_cli.io.netjson` check that with file locations.
    """
    pl = sorted(places, key=lambda p: p.name)
    tr = sorted(transitions, key=lambda t: t.name)
    pidx = {p.name: i for i, p in enumerate(pl)}
    tidx = {t.name: j for j, t in enumerate(tr)}
    P, T = len(pl), len(tr)
    kinds = {"action": ACTION, "random": RANDOM, "timed": TIMED}
    mats: dict[str, tuple[list[int], list[int], list[int]]] = {d: ([], [], []) for d in ("in", "out", "inhibitor")}
    for a in arcs:
        if a.place not in pidx:
            raise GspnrError(f"arc of transition '{a.transition}' names unknown place '{a.place}'")
        if a.transition not in tidx:
            raise GspnrError(f"arc of place '{a.place}' names unknown transition '{a.transition}'")
        rows, cols, vals = mats[a.direction]
        rows.append(tidx[a.transition])
        cols.append(pidx[a.place])
        vals.append(int(a.weight))

    def csr(d: str) -> sp.csr_matrix:
        rows, cols, vals = mats[d]
        m = sp.csr_matrix((np.asarray(vals, dtype=np.int64), (np.asarray(rows, dtype=np.int64),
                                                               np.asarray(cols, dtype=np.int64))),
                          shape=(T, P), dtype=np.int64)
        m.sum_duplicates()
        m.sort_indices()
        return _frozen_csr(m)

    def vec(values: Mapping[str, float] | None, index: dict[str, int], n: int) -> np.ndarray:
        out = np.zeros(n, dtype=np.float64)
        for k, v in (values or {}).items():
            out[index[k]] += v
        return _frozen(out)

    kind = np.array([kinds[t.kind] for t in tr], dtype=np.uint8)
    return Net(
        places=tuple(p.name for p in pl),
        initial=_frozen(np.array([p.tokens for p in pl], dtype=np.int64)),
        role=_frozen(np.array([RESOURCE if p.role == "resource" else ROBOT for p in pl], dtype=np.uint8)),
        place_class=tuple("" if p.role == "resource" else (p.robot_class or "robot") for p in pl),
        transitions=tuple(t.name for t in tr),
        kind=_frozen(kind),
        rate=_frozen(np.array([t.rate if t.kind == "timed" else np.nan for t in tr], dtype=np.float64)),
        weight=_frozen(np.array([(t.weight if t.weight is not None else 1.0) if t.kind == "random" else np.nan
                                 for t in tr], dtype=np.float64)),
        servers=_frozen(np.array([t.servers if t.kind == "timed" else INFINITE for t in tr], dtype=np.int64)),
        priority=_frozen(np.array([0 if t.kind == "timed" else (t.priority or 1) for t in tr], dtype=np.int64)),
        pre=csr("in"), post=csr("out"), inhibit=csr("inhibitor"),
        place_reward=vec(place_rewards, pidx, P),
        place_reward_per_token=vec(place_rewards_per_token, pidx, P),
        transition_reward=vec(transition_rewards, tidx, T),
        name=name,
        provenance=dict(provenance or {}),
    )


def with_provenance(net: Net, name: str, provenance: Mapping[str, Any]) -> Net:
    """The same net under another name/provenance (the net_id does not change)."""
    from dataclasses import replace
    return replace(net, name=name, provenance=dict(provenance))
