"""Reachable markings: hand-derived nets, the paper's examples, and a brute-force reference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, HealthCheck, reject, settings
from hypothesis import strategies as st

from gspnr_cli.errors import GspnrError
from gspnr_cli.io import load_net
from gspnr_cli.planning.mdp import WAIT_COPY, build_mdp, max_exit_rate
from gspnr_cli.model.net import PlaceDef, TransitionDef, build_net
from gspnr_cli.planning.reachability import StateLimitError, DEAD, TANGIBLE, VANISHING, WAIT_FIRE, explore

import reference
from strategies import net_of, random_nets


def figure6():
    """The paper's Figure 6: P1 holds 2 tokens; t1 (rate 2) P1->P2, t2 (rate 1) P1->P3;
    actions t3 P2->P1, t4 P3->P2, t5 P3->P1."""
    return net_of([("P1", 2), ("P2", 0), ("P3", 0)],
                  [TransitionDef("t1", "timed", rate=2.0), TransitionDef("t2", "timed", rate=1.0),
                   ("t3", "action"), ("t4", "action"), ("t5", "action")],
                  [("P1", "t1", "in"), ("P2", "t1", "out"), ("P1", "t2", "in"), ("P3", "t2", "out"),
                   ("P2", "t3", "in"), ("P1", "t3", "out"), ("P3", "t4", "in"), ("P2", "t4", "out"),
                   ("P3", "t5", "in"), ("P1", "t5", "out")])


def _by_marking(ss):
    return {tuple(int(x) for x in m): int(k) for m, k in zip(ss.markings, ss.kind)}


def test_figure6_three_markings():
    ss = explore(figure6())
    assert _by_marking(ss) == {(2, 0, 0): TANGIBLE, (1, 1, 0): VANISHING, (1, 0, 1): VANISHING}
    # from [2,0,0]: t1 with 2 servers busy (infinite servers, 2 tokens), t2 likewise
    out = sorted((ss.net.transitions[t], int(m)) for s, t, m in zip(ss.src, ss.trans, ss.mult) if s == 0)
    assert out == [("t1", 2), ("t2", 2)]


def test_figure1_counts(root):
    net = load_net(str(root / "models/navigation.yaml"))
    ss = explore(net)
    assert ss.counts() == {"markings": 23, "vanishing": 13, "tangible": 10, "dead": 0}
    # a robot that arrives decides at once: two robots share a location place only initially
    loc = [net.place_index[p] for p in ("L1", "L2", "L3")]
    together = [i for i, m in enumerate(ss.markings) if m[loc].sum() == 2]
    assert together == [0]
    w = explore(net, allow_wait=True)
    assert w.counts()["markings"] == 28
    assert len(np.unique(w.src[w.flag == WAIT_FIRE])) == 12
    mdp = build_mdp(w)
    assert mdp.n_states == 40
    assert int((mdp.state_kind == WAIT_COPY).sum()) == 12


def test_figure1_toolbox_rates_one_server_eta_14(root):
    """The MATLAB toolbox tutorial: rates L1-L3 2, L3-L1 5, L1-L2 0.5, L2-L1 8, one server."""
    base = load_net(str(root / "models/navigation.yaml"))
    rates = {"ArrivedL1-L3": 2.0, "ArrivedL3-L1": 5.0, "ArrivedL1-L2": 0.5, "ArrivedL2-L1": 8.0}
    trans = []
    for j, name in enumerate(base.transitions):
        if name in rates:
            trans.append(TransitionDef(name, "timed", rate=rates[name], servers=1))
        else:
            trans.append(TransitionDef(name, "action"))
    net = build_net([PlaceDef(p, int(base.initial[i])) for i, p in enumerate(base.places)], trans, base.arcs())
    ss = explore(net)
    assert ss.counts()["markings"] == 23  # whatever the rates
    assert max_exit_rate(ss) == 13.0
    assert build_mdp(ss).eta == 14.0


def test_shipped_examples_match_reference(root):
    for f in ("models/navigation.yaml", "models/cleaning.yaml"):
        net = load_net(str(root / f))
        for wait in (False, True):
            ss = explore(net, allow_wait=wait)
            markings, kinds, _ = reference.explore(net, allow_wait=wait)
            names = {"tangible": TANGIBLE, "vanishing": VANISHING, "dead": DEAD}
            assert _by_marking(ss) == {m: names[k] for m, k in zip(markings, kinds)}


def test_unbounded_net_is_refused():
    net = net_of([("A", 1), ("B", 0)], [TransitionDef("grow", "timed", rate=1.0)],
                 [("A", "grow", "in"), ("A", "grow", "out"), ("B", "grow", "out")])
    with pytest.raises(GspnrError, match="place 'B' exceeds token_bound 100"):
        explore(net, token_bound=100)


def test_max_states_is_refused():
    net = net_of([("A", 1), ("B", 0)], [TransitionDef("grow", "timed", rate=1.0)],
                 [("A", "grow", "in"), ("A", "grow", "out"), ("B", "grow", "out")])
    with pytest.raises(StateLimitError, match="more than max_states 50") as e:  # a ParameterError, a GspnrError
        explore(net, max_states=50)
    assert e.value.as_options().startswith("more than --max-states 50 reachable markings")


def test_timeless_trap_behind_a_vanishing_chain():
    # A -(go)-> B -(on)-> C, then C and D swap forever: B leads only into the trap
    net = net_of([("A", 1), ("B", 0), ("C", 0), ("D", 0)],
                 [("go", "action"), ("on", "action"), TransitionDef("cd", "random"), TransitionDef("dc", "random")],
                 [("A", "go", "in"), ("B", "go", "out"), ("B", "on", "in"), ("C", "on", "out"),
                  ("C", "cd", "in"), ("D", "cd", "out"), ("D", "dc", "in"), ("C", "dc", "out")])
    with pytest.raises(GspnrError, match=r"timeless trap: 2 vanishing marking\(s\).*reached by go -> on"):
        explore(net)


def test_timeless_trap_reported_with_path():
    # A -(go, action)-> B; B and C swap tokens forever with immediate random transitions
    net = net_of([("A", 1), ("B", 0), ("C", 0)],
                 [("go", "action"), TransitionDef("bc", "random"), TransitionDef("cb", "random")],
                 [("A", "go", "in"), ("B", "go", "out"), ("B", "bc", "in"), ("C", "bc", "out"),
                  ("C", "cb", "in"), ("B", "cb", "out")])
    with pytest.raises(GspnrError, match=r"timeless trap: 2 vanishing marking\(s\).*reached by go"):
        explore(net)


def test_priority_and_inhibitor():
    # hi (priority 2) pre-empts lo; inh is blocked while X holds a token
    net = net_of([("S", 1), ("X", 1), ("H", 0), ("L", 0)],
                 [TransitionDef("hi", "random", priority=2), TransitionDef("lo", "action", priority=1),
                  TransitionDef("inh", "timed", rate=1.0)],
                 [("S", "hi", "in"), ("H", "hi", "out"), ("S", "lo", "in"), ("L", "lo", "out"),
                  ("X", "inh", "in"), ("S", "inh", "inhibitor"), ("S", "inh", "out")])
    ss = explore(net, check_traps=False)
    got = _by_marking(ss)

    def mk(**tokens):
        return tuple(tokens.get(p, 0) for p in net.places)

    # initial: hi and lo enabled, hi wins; then H=1,X=1: inh enabled (S empty) -> S=1 again, X=0
    assert got[mk(S=1, X=1)] == VANISHING
    fired = {ss.net.transitions[t] for s, t in zip(ss.src, ss.trans) if s == 0}
    assert fired == {"hi"}
    assert got[mk(H=1, X=1)] == TANGIBLE
    assert got[mk(S=1, H=1)] == VANISHING  # hi again
    assert got[mk(H=2)] == DEAD
    assert len(got) == 4


def _matches_reference(net, wait, **limits):
    """Check ``explore`` against the dict-based reference: the same markings in the same
    (breadth-first, transition-order) numbering, kinds, and every edge (transition, target,
    busy servers, wait flag); or both refuse the net over ``limits``. Returns the state space
    (None when refused)."""
    try:
        markings, kinds, edges = reference.explore(net, allow_wait=wait, **limits)
    except reference.TooBig:
        with pytest.raises(GspnrError):
            explore(net, allow_wait=wait, check_traps=False, **limits)
        return None
    ss = explore(net, allow_wait=wait, check_traps=False, **limits)
    assert [tuple(int(x) for x in m) for m in ss.markings] == markings
    names = {"tangible": TANGIBLE, "vanishing": VANISHING, "dead": DEAD}
    assert ss.kind.tolist() == [names[k] for k in kinds]
    got = [[] for _ in markings]
    for s, t, d, m, f in zip(ss.src, ss.trans, ss.dst, ss.mult, ss.flag):
        got[int(s)].append((int(t), int(d), int(m), bool(f == WAIT_FIRE)))
    assert got == edges
    return ss


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_nets(), st.booleans())
def test_random_nets_match_reference(net, wait):
    ss = _matches_reference(net, wait, token_bound=6, max_states=3000)
    if ss is None:
        return
    # the fast trap check (backward spreading of "time can pass") agrees with the SCC one, in
    # both forms (numpy, and the exploration kernel's at the end of a compiled run)
    from gspnr_cli.planning import traps as T

    def raises(check) -> bool:
        try:
            check(ss)
        except GspnrError:
            return True
        return False

    assert raises(T.refuse_traps) == raises(T.raise_trap) == raises(lambda s: T.refuse_traps(s, max_rounds=0))
    numpy_left = T.unsafe_left(ss, 64)  # the same fixed point when both settle (-1: not settled)
    assert numpy_left != 0 or not raises(T.raise_trap)
    kernel_left = _kernel_unsafe(net, wait)
    assert numpy_left == kernel_left or -1 in (numpy_left, kernel_left)
    assert raises(lambda s: T.refuse_traps(s, kernel_left)) == raises(T.raise_trap)


def _kernel_unsafe(net, wait, max_states=3000, token_bound=6):
    """The unsafe vanishing markings counted by the trap check of the compiled exploration
    kernel (the same exploration, bit for bit, as the interpreted one)."""
    import os

    from gspnr_cli.planning import reachability as R

    old = os.environ.get("GSPNR_JIT")
    os.environ["GSPNR_JIT"] = "always"
    try:
        ss, unsafe = R._explore(net, wait, max_states, token_bound, None, 20260101, check_traps=True)
    finally:
        if old is None:
            del os.environ["GSPNR_JIT"]
        else:
            os.environ["GSPNR_JIT"] = old
    assert unsafe is not None and ss.n_states <= max_states
    return unsafe


@pytest.mark.parametrize("kernel", [False, True])
def test_trap_check_long_immediate_chain(kernel, monkeypatch):
    """200 immediate steps before time passes (more than the check's rounds): no trap; the same
    chain closed into a loop of immediate firings is one, with the vectorized check (the
    interpreted exploration) and the compiled exploration kernel's alike."""
    monkeypatch.setenv("GSPNR_JIT", "always" if kernel else "never")
    n = 200

    def chain(closed: bool):
        arcs = [("c", "step", "in"), ("c", "step", "out"), ("k", "step", "out"), ("k", "step", "inhibitor", n),
                ("k", "tick", "in", n), ("c", "tick", "in")]
        trans = [("step", "random"), TransitionDef("tick", "timed", rate=1.0)]
        if closed:  # at n, an immediate reset instead of the timed tick
            trans[1] = TransitionDef("tick", "random", weight=1.0)
            arcs += [("c", "tick", "out")]
        return net_of([("c", 1), ("k", 0)], trans, arcs)

    assert explore(chain(False)).n_states == n + 2
    with pytest.raises(GspnrError, match="timeless trap"):
        explore(chain(True))
    if kernel:  # the counts: the kernel's backward sweep settles the open chain at once (numpy's
        # 64 rounds do not: -1), and leaves the n + 1 markings of the closed loop unsafe, as numpy
        from gspnr_cli.planning.traps import unsafe_left as _unsafe_left

        assert _kernel_unsafe(chain(False), False, 1000, 1000) == 0
        assert _unsafe_left(explore(chain(False), check_traps=False), 64) == -1
        closed = explore(chain(True), check_traps=False)
        assert _kernel_unsafe(chain(True), False, 1000, 1000) == _unsafe_left(closed, 64) == n + 1 == closed.n_states


def test_hash_collisions_are_detected_and_retried(root, monkeypatch):
    """With the first seed's lookup hash made weak on purpose (the same multiplier for every
    place, so markings that permute tokens collide), the second hash detects the merge and
    exploration restarts with the next seed: the result is the exact state space."""
    from gspnr_cli.planning import reachability as R

    net = load_net(str(root / "models/cleaning.yaml"))
    expected = explore(net)
    real_init = R.MarkingHasher.__init__
    seeds = []

    def weak(self, n_places, seed):
        real_init(self, n_places, seed)
        seeds.append(seed)
        if len(seeds) == 1:
            self.m1[:] = self.m1[0]

    monkeypatch.setattr(R.MarkingHasher, "__init__", weak)
    got = explore(net)
    assert len(seeds) == 2  # the weak seed failed, the next one succeeded
    assert np.array_equal(got.markings, expected.markings)
    assert np.array_equal(got.dst, expected.dst) and np.array_equal(got.trans, expected.trans)


@st.composite
def wide_nets(draw):
    """Random nets with token counts beyond 8 bits, arc weights beyond the markings' dtype and
    transitions without input places (the storage dtype widens during exploration)."""
    P = draw(st.integers(2, 4))
    T = draw(st.integers(1, 4))
    places = [(f"p{i}", draw(st.sampled_from([0, 1, 3, 254, 300]))) for i in range(P)]
    trans, arcs = [], []
    for j in range(T):
        kind = draw(st.sampled_from(["action", "random", "timed"]))
        name = f"t{j}"
        if kind == "timed":
            trans.append(TransitionDef(name, "timed", rate=2.0, servers=draw(st.sampled_from([0, 1, 2]))))
        else:
            trans.append(TransitionDef(name, kind, weight=1.0 if kind == "random" else None))
        for p in draw(st.lists(st.integers(0, P - 1), min_size=0, max_size=2, unique=True)):
            arcs.append((f"p{p}", name, "in", draw(st.sampled_from([1, 2, 256, 300]))))
        for p in draw(st.lists(st.integers(0, P - 1), min_size=0, max_size=2, unique=True)):
            arcs.append((f"p{p}", name, "out", draw(st.sampled_from([1, 3, 300]))))
        if draw(st.booleans()):
            arcs.append((f"p{draw(st.integers(0, P - 1))}", name, "inhibitor", draw(st.sampled_from([1, 256, 400]))))
    return net_of(places, trans, arcs)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(wide_nets(), st.booleans())
def test_wide_random_nets_match_reference(net, wait):
    """As above where tokens outgrow 8 bits and weights outgrow the markings' dtype."""
    ss = _matches_reference(net, wait, token_bound=700, max_states=1500)
    if ss is not None:
        top = int(ss.markings.max(initial=0))
        assert ss.markings.dtype == (np.uint8 if top < 256 else np.uint16)


def test_dtype_widens_during_exploration():
    """A counter that grows by 3 until an inhibitor at 256 stops it: exploration starts with
    8-bit markings and widens to 16 bits on the way; a weight-300 arc never enables."""
    net = net_of([("count", 0), ("robot", 1)],
                 [TransitionDef("tick", "timed", rate=1.0), TransitionDef("big", "timed", rate=1.0)],
                 [("robot", "tick", "in"), ("robot", "tick", "out"), ("count", "tick", "out", 3),
                  ("count", "tick", "inhibitor", 256), ("count", "big", "in", 300)])
    ss = explore(net)
    assert ss.markings.dtype == np.uint16
    assert ss.markings[:, 0].tolist() == list(range(0, 259, 3))
    assert ss.kind.tolist() == [TANGIBLE] * 86 + [DEAD]
    tick = net.transitions.index("tick")
    assert ss.dst.tolist() == list(range(1, 87)) and ss.trans.tolist() == [tick] * 86


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_nets(), st.booleans())
def test_mdp_matches_reference_choice_by_choice(net, wait):
    try:
        ss = explore(net, allow_wait=wait, check_traps=False, token_bound=6, max_states=3000)
    except GspnrError:  # unbounded or large: the reference would be slow
        reject()  # beyond the reference: an invalid example, not a pass
    _mdp_matches_reference(ss)


@pytest.mark.parametrize("name", ["navigation.yaml", "navigation_manual.toml", "cleaning.yaml"])
@pytest.mark.parametrize("wait", [False, True])
def test_shipped_mdps_match_reference_choice_by_choice(root, name, wait):
    _mdp_matches_reference(explore(load_net(str(root / "models" / name)), allow_wait=wait, check_traps=False))


def _mdp_matches_reference(ss):
    """build_mdp against the reference MDP: per state, the same choices in the same order
    (actions by transition, random switch, wait/stay), with equal rewards, durations and
    successor distributions (wait copies included)."""
    from gspnr_cli.planning.mdp import RANDOM_SWITCH, STAY, WAIT

    _, _, states, eta = reference.mdp(ss.net, allow_wait=ss.allow_wait)
    mdp = build_mdp(ss)
    assert mdp.eta == pytest.approx(eta, rel=1e-12)
    key = [int(m) if mdp.state_kind[s] != WAIT_COPY else ("wait", int(m)) for s, m in enumerate(mdp.marking)]
    assert sorted(map(str, key)) == sorted(map(str, states))
    label = {RANDOM_SWITCH: "random", WAIT: "wait", STAY: "stay"}
    for s, k in enumerate(key):
        rows = range(mdp.row_start[s], mdp.row_start[s + 1])
        got = []
        for c in rows:
            row = mdp.P.getrow(c)
            succ = {key[j]: p for j, p in zip(row.indices, row.data)}
            code = int(mdp.code[c])
            got.append((label.get(code, code), mdp.reward[c], mdp.duration[c], succ))
        want = states[k]
        assert [g[0] for g in got] == [w[0] for w in want]
        for (_, r1, d1, s1), (_, r2, d2, s2) in zip(got, want):
            assert r1 == pytest.approx(r2, abs=1e-12) and d1 == pytest.approx(d2, abs=1e-15)
            s2 = {j: p for j, p in s2.items() if p != 0}
            assert set(s1) == set(s2) and all(s1[j] == pytest.approx(s2[j], abs=1e-12) for j in s2)


def _mdp_arrays(mdp):
    return [(k, getattr(mdp, k)) for k in ("row_start", "reward", "duration", "code", "state_kind", "marking")] + \
        [("P.data", mdp.P.data), ("P.indices", mdp.P.indices), ("P.indptr", mdp.P.indptr)]


def _same_mdp(a, b):
    assert a.P.shape == b.P.shape and a.eta == b.eta
    for (k, x), (_, y) in zip(_mdp_arrays(a), _mdp_arrays(b)):
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), k


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_nets(), st.booleans())
def test_mdp_rows_are_merged_as_scipy_merges_them(net, wait):
    """build_mdp merges each row's entries itself (stable sort by column, equal columns summed
    in order, zeros dropped); scipy's sum_duplicates + eliminate_zeros on the raw rows give the
    same bits."""
    from gspnr_cli.planning.mdp import _build_mdp

    try:
        ss = explore(net, allow_wait=wait, check_traps=False, token_bound=6, max_states=3000)
    except GspnrError:
        reject()  # beyond the reference: an invalid example, not a pass
    _same_mdp(build_mdp(ss), _build_mdp(ss, None, merge=False))


def test_long_rows_with_many_firings_to_one_marking_are_left_to_scipy():
    """A tangible marking with 20 timed firings, 18 of them back to itself (rates 1/3, so the
    order of the sums shows): a row of more than 16 entries with one column 19 times, which
    scipy's sort may reorder; the kernel hands it to scipy and the bits are scipy's."""
    from gspnr_cli.planning import mdp as M

    loops = [TransitionDef(f"s{i}", "timed", rate=1.0 / 3.0 + i) for i in range(18)]
    net = net_of([("p", 1), ("q", 0)], loops + [TransitionDef("go", "timed", rate=0.7),
                                                TransitionDef("back", "timed", rate=0.1)],
                 [("p", f"s{i}", "in") for i in range(18)] + [("p", f"s{i}", "out") for i in range(18)]
                 + [("p", "go", "in"), ("q", "go", "out"), ("q", "back", "in"), ("p", "back", "out")])
    ss = explore(net)
    got = build_mdp(ss)
    _same_mdp(got, M._build_mdp(ss, None, merge=False))
    row = got.P.getrow(int(got.row_start[0]))
    assert row.indices.tolist() == [0, 1]
    assert row.data.sum() == pytest.approx(1.0, abs=1e-12)
    assert row.data[1] == pytest.approx(0.7 / got.eta, rel=1e-12)


def _explored(net, wait, mode):
    import os

    old = os.environ.get("GSPNR_JIT")
    os.environ["GSPNR_JIT"] = mode
    try:
        ss = explore(net, allow_wait=wait, token_bound=700, max_states=1500)
        mdp = build_mdp(ss)
    except GspnrError as e:
        return str(e)
    finally:
        if old is None:
            del os.environ["GSPNR_JIT"]
        else:
            os.environ["GSPNR_JIT"] = old
    return [(k, a.dtype, a.tobytes()) for k, a in
            [(k, getattr(ss, k)) for k in ("markings", "kind", "src", "trans", "dst", "mult", "flag", "parent")]
            + _mdp_arrays(mdp)]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(wide_nets(), st.booleans())
def test_compiled_and_interpreted_kernels_agree_on_wide_nets(net, wait):
    """The exploration and MDP kernels, interpreted and compiled, on nets whose markings widen
    past 8 bits, hit the token bound or the state limit: the same arrays, or the same error."""
    assert _explored(net, wait, "never") == _explored(net, wait, "always")


def _depths(ss):
    """Each state's breadth-first depth, from its parent edges (state 0: depth 0)."""
    depth = np.zeros(ss.n_states, dtype=np.int64)
    for s in range(1, ss.n_states):  # parents come before their children
        depth[s] = depth[int(ss.src[ss.parent[s]])] + 1
    return depth


@pytest.mark.parametrize("mode", ["never", "always"])
def test_progress_once_per_level(root, mode, monkeypatch):
    """``progress(n, levels)`` after each level, the last one (that finds nothing new)
    included: the states found so far (depth <= levels) and the levels done, interpreted and
    compiled alike; the kernel's run through several levels per call is the same state space."""
    monkeypatch.setenv("GSPNR_JIT", mode)
    net = load_net(str(root / "models/cleaning_rooms.yaml"))
    seen = []
    ss = explore(net, progress=lambda n, levels: seen.append((n, levels)))
    depth = _depths(ss)
    assert ss.levels == depth.max() + 1 and len(seen) == ss.levels
    assert seen == [(int((depth <= k).sum()), k) for k in range(1, ss.levels + 1)]
    plain = explore(net)
    for k in ("markings", "kind", "src", "trans", "dst", "mult", "flag", "parent"):
        assert getattr(ss, k).tobytes() == getattr(plain, k).tobytes(), k


@pytest.mark.parametrize("mode", ["never", "always"])
def test_checkpoints_within_levels_change_nothing(mode, monkeypatch):
    """Chunks of a single row (a checkpoint after every row, where the kernel returns to widen
    the markings and multiplicities): the same arrays as one chunk per level, and the same
    error over the token bound."""
    from gspnr_cli.planning import reachability as R

    monkeypatch.setenv("GSPNR_JIT", mode)
    net = net_of([("count", 0), ("robot", 1)],
                 [TransitionDef("tick", "timed", rate=1.0), TransitionDef("drain", "timed", rate=0.5)],
                 [("robot", "tick", "in"), ("robot", "tick", "out"), ("count", "tick", "out", 3),
                  ("count", "tick", "inhibitor", 300), ("count", "drain", "in"), ("count", "drain", "out")])
    wide = explore(net)
    with pytest.raises(GspnrError) as whole:
        explore(net, token_bound=100)
    monkeypatch.setattr(R._Exploration, "CHUNK_STEPS", 1)
    rows = explore(net)
    assert rows.markings.dtype == np.uint16 and rows.mult.dtype == np.uint16 and rows.levels == wide.levels
    for k in ("markings", "kind", "src", "trans", "dst", "mult", "flag", "parent"):
        assert getattr(rows, k).dtype == getattr(wide, k).dtype, k
        assert getattr(rows, k).tobytes() == getattr(wide, k).tobytes(), k
    with pytest.raises(GspnrError) as chunked:
        explore(net, token_bound=100)
    assert str(chunked.value) == str(whole.value) and "exceeds token_bound 100" in str(whole.value)
    assert "exceeds --token-bound 100" in whole.value.as_options()


def test_work_counts_places_transitions_firings_and_new_markings(root, monkeypatch):
    """The work that decides when the compiled kernel takes over: per row its places and
    transitions, per firing one step, per new marking its places (the copy); the interpreted
    kernel's first call gets the rows of that many units left (a row's steps at EXPLORE_STEP
    units each, the solve's SOLVE_UNITS per edge and two per marking; one new marking and one
    firing per row assumed), later calls the units per row seen so far."""
    from gspnr_cli import jit
    from gspnr_cli.planning import reachability as R

    monkeypatch.setenv("GSPNR_JIT", "never")
    net = load_net(str(root / "models/cleaning.yaml"))
    done = []
    finish = R._Exploration.finish
    monkeypatch.setattr(R._Exploration, "finish", lambda self: done.append(self) or finish(self))
    ss = explore(net)
    ex, P, T = done[0], net.n_places, net.n_transitions
    assert ex.rows == ss.n_states
    assert ex.work == (P + T) * ss.n_states + len(ss.src) + P * (ss.n_states - 1)
    fresh = R._Exploration(net, R._Arcs(net), R.MarkingHasher(P, 1), False, np.uint8, np.int32, np.uint8)
    assert fresh._units_per_row() == R.kernel_units(R.EXPLORE_STEP * (2 * P + T + 1) + R.SOLVE_UNITS * 3) / R.EXPLORE_SHARE
    monkeypatch.setattr(jit, "compiles_from", lambda: 10 * fresh._units_per_row())
    assert fresh._interpreted_rows() == 10
    # 29.5 rows of the units per row seen so far left: 30 rows
    per_row = R.kernel_units(R.EXPLORE_STEP * ex.work / ex.rows + R.SOLVE_UNITS * (ex.e + 2 * ex.n) / ex.rows) \
        / R.EXPLORE_SHARE
    assert ex._units_per_row() == pytest.approx(per_row)
    monkeypatch.setattr(jit, "compiles_from", lambda: ex.expected_units() + 29.5 * per_row)
    assert ex._interpreted_rows() == 30
