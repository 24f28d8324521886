"""Runs of a net straight from its arrays: enabling, choices, firing and the race of the timed
transitions computed on the fly, one marking per run, no state space.

This is the firing core that both the net-level simulator (:mod:`gspnr_cli.simulation.net_engine`)
and the online planner's rollouts (:mod:`gspnr_cli.control.planner`) run on. Its semantics are
exactly those of the exploration (:mod:`gspnr_cli.planning.reachability`, ``docs/semantics.md``
sections 4-5), read from the same tables (:class:`reachability._Arcs`):

- the enabled transitions of a marking are those whose input and inhibitor conditions hold; the
  immediate ones (action, random) of the highest enabled priority pre-empt every timed one;
- a vanishing marking offers one *choice* per enabled action transition of that priority (by
  transition index), then the *random switch* when random transitions are among them, then,
  with ``allow_wait``, *wait* when an action and a timed transition are both enabled (codes:
  the transition index, :data:`SWITCH`, :data:`WAIT`: the MDP's codes);
- a tangible marking, or a vanishing one after *wait* (its *wait copy*), races its timed
  transitions with effective rates ``rate x min(enabling degree, servers)``; a marking where
  nothing is enabled is dead.

:func:`run_block` advances runs by up to one block of events (its random numbers are given:
:func:`block_numbers` makes them from a key per run and the run's event counter, so a run's
``k``-th event uses the same numbers however runs are grouped). Controllers inside the kernel
(:data:`RANDOM_MODE`, :data:`FIRST_MODE`, :data:`RULES_MODE`: compiled rule tables, see
:class:`PolicyTables`) decide without leaving it; an *external* controller pauses a run at each
decision (a vanishing marking with two choices or more) for the caller to decide.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gspnr_cli import jit
from gspnr_cli.model.net import ACTION, RANDOM, TIMED, Net

__all__ = ["BAD_FORCE", "CMP_CODES", "DEFER", "DONE", "FALLBACK_CODES", "FIRST_MODE", "MISSING", "NO_ERROR",
           "NO_FORCE", "NetTables", "OP_AND", "OP_ATOM", "OP_NOT", "OP_OR", "PAUSED", "PolicyTables", "RANDOM_MODE",
           "RULES_MODE", "RUNNING", "SWITCH", "WAIT", "ZENO", "ZENO_STEPS", "block_numbers", "choices", "enabled",
           "net_tables", "place_rate", "policy_tables", "run_block", "run_keys"]

SWITCH, WAIT = -1, -2  # the MDP's codes (planning.mdp.RANDOM_SWITCH, WAIT)
NO_FORCE = -9  # force[r]: no choice imposed on run r's next decision
DEFER = -8  # force[r]: the next decision is the controller's own (the planner defers to its base)
RANDOM_MODE, FIRST_MODE, RULES_MODE = 0, 1, 2
FALLBACK_CODES = {"random": 0, "first": 1, "error": 2}
# active[r]: done, running, paused at a decision (external controllers)
DONE, RUNNING, PAUSED = 0, 1, 2
# err: [run, kind, 0, 0] of the lowest run that failed (kind: ZENO, MISSING, BAD_FORCE)
ZENO, MISSING, BAD_FORCE = 0, 1, 2
NO_ERROR = np.iinfo(np.int64).max
ZENO_STEPS = 1_000_000  # immediate steps in a row after which a run is taken to loop forever
# predicate programs (postfix): ATOM a, NOT, AND, OR
OP_ATOM, OP_NOT, OP_AND, OP_OR = 0, 1, 2, 3
CMP_CODES = {"<": 0, "<=": 1, "==": 2, "!=": 3, ">=": 4, ">": 5}
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


@dataclass(frozen=True, eq=False)
class NetTables:
    """The net's arrays as :func:`run_block` reads them (``args``), from the exploration's tables."""

    net: Net
    allow_wait: bool
    args: tuple

    @property
    def n_places(self) -> int:
        return self.net.n_places

    @property
    def n_transitions(self) -> int:
        return self.net.n_transitions


def net_tables(net: Net, allow_wait: bool = False) -> NetTables:
    """:class:`NetTables` of ``net`` (``allow_wait``: vanishing markings offer the wait action)."""
    from gspnr_cli.planning.reachability import _Arcs

    a = _Arcs(net)
    T = net.n_transitions
    rate = np.where(net.kind == TIMED, np.nan_to_num(net.rate), 0.0)
    weight = np.where(net.kind == RANDOM, np.nan_to_num(net.weight), 0.0)
    trew = np.zeros(T + 1)
    trew[:T] = net.transition_reward
    args = (a.anchor_ptr, a.anchor_t, a.n_in, a.in_place, a.in_weight, a.n_inh, a.inh_place, a.inh_weight,
            a.no_input.astype(np.intp), a.immediate.astype(np.bool_), (net.kind == ACTION).astype(np.bool_),
            (net.kind == RANDOM).astype(np.bool_), a.priority.astype(np.int64), a.cap, rate, weight, trew,
            a.inc_ptr, a.inc_count, a.inc_place, a.inc_value, np.asarray(net.place_reward, np.float64),
            np.asarray(net.place_reward_per_token, np.float64), bool(allow_wait))
    return NetTables(net, bool(allow_wait), args)


@dataclass(frozen=True, eq=False)
class PolicyTables:
    """A controller the kernel runs itself, and the ``--until`` predicate, as plain arrays.

    ``mode``: RANDOM_MODE (uniform over a state's choices), FIRST_MODE (its first choice),
    RULES_MODE (the rules below); ``external``: pause at each decision instead (a planner's),
    the mode deciding where the caller defers (``force[r] = DEFER``). Rules (``docs/rules.md``): rule ``i``'s
    condition is program ``i`` (``prog[prog_ptr[i]:prog_ptr[i + 1]]``, postfix, empty: always
    holds), its patterns ``pat_lut[pat_ptr[i]:pat_ptr[i + 1]]`` (bool per choice code ``c``, at
    column ``c + 3``). Atoms: ``sum(coef x m[place]) + const OP 0`` over
    ``atom_ptr``/``atom_place``/``atom_coef``. Program ``n_rules`` is the ``--until`` target
    (``has_target``). ``fallback``: 0 random, 1 first, 2 error (a run stops with an error)."""

    mode: int
    n_rules: int = 0
    prog_ptr: np.ndarray = None  # type: ignore[assignment]
    prog: np.ndarray = None  # type: ignore[assignment]
    atom_ptr: np.ndarray = None  # type: ignore[assignment]
    atom_place: np.ndarray = None  # type: ignore[assignment]
    atom_coef: np.ndarray = None  # type: ignore[assignment]
    atom_const: np.ndarray = None  # type: ignore[assignment]
    atom_op: np.ndarray = None  # type: ignore[assignment]
    pat_ptr: np.ndarray = None  # type: ignore[assignment]
    pat_lut: np.ndarray = None  # type: ignore[assignment]
    fallback: int = 0
    has_target: bool = False
    external: bool = False  # pause at each decision (a planner decides), the mode deciding when it defers

    def args(self) -> tuple:
        return (self.mode, self.n_rules, self.prog_ptr, self.prog, self.atom_ptr, self.atom_place, self.atom_coef,
                self.atom_const, self.atom_op, self.pat_ptr, self.pat_lut, self.fallback, self.has_target,
                self.external)


def policy_tables(mode: int, n_transitions: int, programs: list[tuple[list[int], list[tuple]]] | None = None,
                  patterns: list[list[np.ndarray]] | None = None, fallback: int = 0,
                  target: tuple[list[int], list[tuple]] | None = None, external: bool = False) -> PolicyTables:
    """Assemble :class:`PolicyTables`. ``programs[i]`` (rule ``i``'s condition) and ``target``
    are ``(postfix ops, atoms)``, an op ``OP_ATOM`` followed by its atom's index within that
    program's atoms; an atom is ``(places, coefs, const, op)``; ``patterns[i]`` the bool lookup
    tables (length ``n_transitions + 3``) of rule ``i``'s patterns in order."""
    programs = list(programs or [])
    patterns = list(patterns or [])
    n_rules = len(programs)
    progs = programs + [target if target is not None else ([], [])]
    prog_ptr, prog, atoms = [0], [], []
    for ops, prog_atoms in progs:
        base = len(atoms)
        atoms.extend(prog_atoms)
        i = 0
        while i < len(ops):
            prog.append(ops[i])
            if ops[i] == OP_ATOM:
                prog.append(ops[i + 1] + base)
                i += 1
            i += 1
        prog_ptr.append(len(prog))
    atom_ptr, atom_place, atom_coef = [0], [], []
    for places, coefs, _, _ in atoms:
        atom_place.extend(places)
        atom_coef.extend(coefs)
        atom_ptr.append(len(atom_place))
    pat_ptr, luts = [0], []
    for pats in patterns:
        luts.extend(pats)
        pat_ptr.append(len(luts))
    W = n_transitions + 3
    lut = np.zeros((max(len(luts), 1), W), dtype=np.bool_)
    for i, row in enumerate(luts):
        lut[i] = row
    i64 = lambda x: np.asarray(x, dtype=np.int64)  # noqa: E731
    return PolicyTables(mode=int(mode), n_rules=n_rules, prog_ptr=i64(prog_ptr), prog=i64(prog + [0]),
                        atom_ptr=i64(atom_ptr), atom_place=i64(atom_place + [0]), atom_coef=i64(atom_coef + [0]),
                        atom_const=i64([a[2] for a in atoms] + [0]), atom_op=i64([a[3] for a in atoms] + [0]),
                        pat_ptr=i64(pat_ptr), pat_lut=lut, fallback=int(fallback), has_target=target is not None,
                        external=bool(external))


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64's finalizer (uint64, wrapping)."""
    x = x ^ (x >> np.uint64(30))
    x = x * np.uint64(0xBF58476D1CE4E5B9)
    x = x ^ (x >> np.uint64(27))
    x = x * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def run_keys(seed: int, runs: np.ndarray, salt: int = 0) -> np.ndarray:
    """The random key of each run (uint64): a function of ``(seed, salt, run)`` only."""
    with np.errstate(over="ignore"):
        base = _mix(np.array([seed & 0xFFFFFFFFFFFFFFFF], dtype=np.uint64) + _GOLDEN)
        base = _mix(base ^ _mix(np.array([salt & 0xFFFFFFFFFFFFFFFF], dtype=np.uint64) * _GOLDEN + np.uint64(1)))
        return _mix(base + np.asarray(runs, dtype=np.uint64) * _GOLDEN)


def block_numbers(keys: np.ndarray, events: np.ndarray, width: int, U: np.ndarray, E: np.ndarray) -> None:
    """Fill ``U[i, j]`` (uniform in [0, 1)) and ``E[i, j]`` (standard exponential) with the numbers of
    event ``events[i] + j`` of the run with key ``keys[i]``: counter-based, so a run's ``k``-th
    event always gets the same two numbers."""
    with np.errstate(over="ignore"):
        ctr = (np.asarray(events, dtype=np.uint64)[:, None] + np.arange(width, dtype=np.uint64)[None, :])
        x = _mix(keys[:, None] + ctr * np.uint64(2) * _GOLDEN)
        y = _mix(x ^ np.uint64(0xD1B54A32D192ED03))
    U[:, :width] = (x >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)
    E[:, :width] = -np.log(((y >> np.uint64(11)).astype(np.float64) + 1.0) * (1.0 / 9007199254740992.0))


def enabled(tables: NetTables, marking: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The enabled transitions of one marking (sorted) and their enabling degrees (numpy)."""
    net = tables.net
    m = np.asarray(marking, dtype=np.int64)
    pre, inh = net.pre, net.inhibit
    T = net.n_transitions
    rows = np.repeat(np.arange(T), np.diff(pre.indptr))
    deg = np.full(T, np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(deg, rows, m[pre.indices] // pre.data)
    deg[np.diff(pre.indptr) == 0] = 1
    irows = np.repeat(np.arange(T), np.diff(inh.indptr))
    blocked = np.zeros(T, dtype=bool)
    blocked[irows[m[inh.indices] >= inh.data]] = True
    deg[blocked] = 0
    ts = np.flatnonzero(deg > 0)
    return ts, deg[ts]


def choices(tables: NetTables, marking: np.ndarray, wait_copy: bool = False) -> list[int]:
    """The choice codes of a marking, in the MDP's order: the enabled action transitions of the
    top priority by index, :data:`SWITCH`, :data:`WAIT`; ``[]`` for a tangible or dead marking
    or a wait copy (no decision there)."""
    net = tables.net
    ts, _ = enabled(tables, marking)
    if wait_copy or len(ts) == 0:
        return []
    imm = ts[net.kind[ts] != TIMED]
    if len(imm) == 0:
        return []
    top = imm[net.priority[imm] == net.priority[imm].max()]
    acts = [int(t) for t in top if net.kind[t] == ACTION]
    out = acts + ([SWITCH] if (net.kind[top] == RANDOM).any() else [])
    if tables.allow_wait and acts and (net.kind[ts] == TIMED).any():
        out.append(WAIT)
    return out


def place_rate(tables: NetTables, marking: np.ndarray) -> float:
    """Place reward per unit of time in ``marking``."""
    net = tables.net
    m = np.asarray(marking, dtype=np.float64)
    return float((m > 0) @ net.place_reward + m @ net.place_reward_per_token)


@jit.kernel
def run_block(lo, hi, U, E, M, wc, t, rew, ev, zc, active, force, H, finite_h, max_events, light,
              anchor_ptr, anchor_t, n_in, in_place, in_weight, n_inh, inh_place, inh_weight, no_input,
              immediate, action, rnd, priority, cap, rate, weight, trew, inc_ptr, inc_count, inc_place,
              inc_value, pr, prt, allow_wait,
              mode, n_rules, prog_ptr, prog, atom_ptr, atom_place, atom_coef, atom_const, atom_op,
              pat_ptr, pat_lut, fallback, has_target, external,
              grid, gi, g_tok, g_reward, tok_places, tmap, hist,
              o_time, o_reward, o_events, o_hit, o_missing, o_trunc, firings, ftime, err, nb):
    """Advance runs ``lo <= r < hi`` with ``active[r] == RUNNING`` by up to ``nb`` events each
    (event ``j`` of this call uses ``U[r, j]``, ``E[r, j]``), from marking ``M[r]`` (``wc[r]``: in
    its wait copy) at time ``t[r]`` with reward ``rew[r]`` so far. Returns the events done.

    Per event (module docstring for the semantics): in a vanishing marking the choice is
    ``force[r]`` when set (then cleared; a code that is not a choice of the marking is error
    BAD_FORCE), the only one when there is one, else the controller's (``mode``; ``external``
    pauses the run, ``active[r] = PAUSED``, before the event, unless ``force[r]`` is DEFER); the random switch draws a random
    transition by weight, wait moves to the wait copy. In a timed state the sojourn is ``E / exit
    rate``, the transition drawn by effective rate; past the horizon ``H`` the run accrues place
    rewards up to ``H`` and stops. A dead marking stops the run (at ``H`` when finite). A run
    also stops at the target (``has_target``: checked after each event), or after ``max_events``
    (``o_trunc``). ``light`` skips the per-transition outputs (rollouts). One uniform serves
    each event: the part of it left over by one draw is the next draw's uniform."""
    P = M.shape[1]
    T = len(n_in)
    G = len(grid)
    K = len(tok_places)
    buf_t = np.zeros(T + 1, np.int64)
    buf_d = np.zeros(T + 1, np.int64)
    ch = np.zeros(T + 3, np.int64)
    stack = np.zeros(len(prog) + 1, np.bool_)

    def holds(i, r):
        # program i (postfix; rule i's condition, or the target's at n_rules) on M[r]; empty: True
        sp = 0
        pc = prog_ptr[i]
        while pc < prog_ptr[i + 1]:
            op = prog[pc]
            if op == 0:
                a = prog[pc + 1]
                val = atom_const[a]
                for q in range(atom_ptr[a], atom_ptr[a + 1]):
                    val += atom_coef[q] * M[r, atom_place[q]]
                o = atom_op[a]
                stack[sp] = (val < 0) if o == 0 else (val <= 0) if o == 1 else (val == 0) if o == 2 else \
                    (val != 0) if o == 3 else (val >= 0) if o == 4 else (val > 0)
                sp += 1
                pc += 2
            else:
                if op == 1:
                    stack[sp - 1] = not stack[sp - 1]
                elif op == 2:
                    sp -= 1
                    stack[sp - 1] = stack[sp - 1] and stack[sp]
                else:
                    sp -= 1
                    stack[sp - 1] = stack[sp - 1] or stack[sp]
                pc += 1
        return stack[0] if sp > 0 else True

    done = 0
    for r in range(lo, hi):
        if active[r] != 1:
            continue
        c = 0
        while c < nb:
            # --- the enabled transitions and the place reward rate of M[r]
            n_en = 0
            rho = 0.0
            for p in range(P):
                tok = M[r, p]
                if tok == 0:
                    continue
                if pr[p] != 0.0:
                    rho += pr[p]
                if prt[p] != 0.0:
                    rho += prt[p] * tok
                for a in range(anchor_ptr[p], anchor_ptr[p + 1]):
                    tt = anchor_t[a]
                    w = in_weight[0, tt]
                    deg = tok if w == 1 else tok // w
                    for k in range(1, n_in[tt]):
                        q = M[r, in_place[k, tt]] // in_weight[k, tt]
                        if q < deg:
                            deg = q
                    for k in range(n_inh[tt]):
                        if M[r, inh_place[k, tt]] >= inh_weight[k, tt]:
                            deg = 0
                    if deg > 0:
                        buf_t[n_en] = tt
                        buf_d[n_en] = deg
                        n_en += 1
            for j in range(len(no_input)):
                tt = no_input[j]
                deg = 1
                for k in range(n_inh[tt]):
                    if M[r, inh_place[k, tt]] >= inh_weight[k, tt]:
                        deg = 0
                if deg > 0:
                    buf_t[n_en] = tt
                    buf_d[n_en] = deg
                    n_en += 1
            best = -1
            has_timed = False
            for i in range(n_en):
                tt = buf_t[i]
                if immediate[tt]:
                    if priority[tt] > best:
                        best = priority[tt]
                else:
                    has_timed = True
            vanishing = best >= 0 and wc[r] == 0
            t0 = t[r]
            rw = rew[r]
            stop = False
            fired = -1  # the transition fired (T: the move to a wait copy)
            u = U[r, c]
            if vanishing:
                n_act = 0
                wsum = 0.0
                for i in range(n_en):
                    tt = buf_t[i]
                    if immediate[tt] and priority[tt] == best:
                        if action[tt]:
                            j = n_act  # insertion by index
                            while j > 0 and ch[j - 1] > tt:
                                ch[j] = ch[j - 1]
                                j -= 1
                            ch[j] = tt
                            n_act += 1
                        else:
                            wsum += weight[tt]
                nc = n_act
                if wsum > 0.0:
                    ch[nc] = -1
                    nc += 1
                if allow_wait and n_act > 0 and has_timed:
                    ch[nc] = -2
                    nc += 1
                code = -9
                deferred = force[r] == -8
                if deferred:
                    force[r] = -9
                if force[r] != -9:
                    code = force[r]
                    force[r] = -9
                    ok = False
                    for i in range(nc):
                        if ch[i] == code:
                            ok = True
                    if not ok:
                        if r < err[0]:
                            err[0] = r
                            err[1] = 2
                        active[r] = 0
                        break
                elif nc == 1:
                    code = ch[0]
                elif external and not deferred:
                    active[r] = 2
                    break
                elif mode == 0:
                    k = int(u * nc)
                    if k >= nc:
                        k = nc - 1
                    u = u * nc - k
                    code = ch[k]
                elif mode == 1:
                    code = ch[0]
                else:  # rules: the first rule that applies decides (its patterns first: cheaper)
                    for i in range(n_rules):
                        pick = -1
                        nm = 0
                        for pi in range(pat_ptr[i], pat_ptr[i + 1]):
                            for j in range(nc):
                                if pat_lut[pi, ch[j] + 3]:
                                    nm += 1
                            if nm > 0:
                                pick = pi
                                break
                        if pick < 0:
                            continue
                        if not holds(i, r):
                            continue
                        k = int(u * nm)
                        if k >= nm:
                            k = nm - 1
                        u = u * nm - k
                        for j in range(nc):
                            if pat_lut[pick, ch[j] + 3]:
                                if k == 0:
                                    code = ch[j]
                                    break
                                k -= 1
                        break
                    if code == -9:  # missing: the fallback decides
                        o_missing[r] += 1
                        if fallback == 2:
                            if r < err[0]:
                                err[0] = r
                                err[1] = 1
                            active[r] = 0
                            break
                        if fallback == 1:
                            code = ch[0]
                        else:
                            k = int(u * nc)
                            if k >= nc:
                                k = nc - 1
                            u = u * nc - k
                            code = ch[k]
                if code == -1:  # the random switch: a random transition of the top priority by weight
                    x = u * wsum
                    acc = 0.0
                    for i in range(n_en):
                        tt = buf_t[i]
                        if immediate[tt] and priority[tt] == best and rnd[tt]:
                            fired = tt
                            acc += weight[tt]
                            if x < acc:
                                break
                elif code == -2:
                    fired = T
                    wc[r] = 1
                else:
                    fired = code
                zc[r] += 1
                if zc[r] > 1000000:
                    if r < err[0]:
                        err[0] = r
                        err[1] = 0
                    active[r] = 0
                    break
                tn = t0
            elif not has_timed:  # dead: stays until the horizon
                tn = H if finite_h else t0
                stop = True
            else:  # the race of the timed transitions
                total = 0.0
                for i in range(n_en):
                    tt = buf_t[i]
                    if not immediate[tt]:
                        total += rate[tt] * min(buf_d[i], cap[tt])
                tau = E[r, c] / total
                t1 = t0 + tau
                g = gi[r]
                if g < G and grid[g] < t1:
                    while g < G and grid[g] < t1:
                        for k in range(K):
                            g_tok[r, g, k] = M[r, tok_places[k]]
                        g_reward[r, g] = rw + rho * (grid[g] - t0)
                        g += 1
                    gi[r] = g
                if t1 > H:
                    rw += rho * (H - t0) + 0.0
                    tn = H
                    stop = True
                else:
                    x = u * total
                    acc = 0.0
                    for i in range(n_en):
                        tt = buf_t[i]
                        if not immediate[tt]:
                            fired = tt
                            acc += rate[tt] * min(buf_d[i], cap[tt])
                            if x < acc:
                                break
                    rw += rho * tau
                    tn = t1
                    wc[r] = 0
                    zc[r] = 0
            if fired >= 0:
                rw += trew[fired]
                if fired < T:
                    for q in range(inc_ptr[fired], inc_ptr[fired] + inc_count[fired]):
                        M[r, inc_place[q]] += inc_value[q]
                ev[r] += 1
                done += 1
                if not light:
                    firings[r, fired] += 1
                    ftime[r, fired] += tn
                    if G > 0:
                        mm = tmap[fired]
                        if mm >= 0:
                            hist[r, mm, gi[r]] += 1
                if has_target and prog_ptr[n_rules + 1] > prog_ptr[n_rules] and holds(n_rules, r):
                        o_hit[r] = tn
                        stop = True
                if not stop and ev[r] >= max_events:
                    o_trunc[r] = True
                    stop = True
            t[r] = tn
            rew[r] = rw
            c += 1
            if stop:
                g = gi[r]
                while g < G:
                    for k in range(K):
                        g_tok[r, g, k] = M[r, tok_places[k]]
                    g_reward[r, g] = rw
                    g += 1
                gi[r] = g
                o_time[r] = tn
                o_reward[r] = rw
                o_events[r] = ev[r]
                active[r] = 0
                break
    return done
