"""Compiled loops of the state-space exploration (:mod:`gspnr_cli.jit` kernels).

:func:`explore_rows` does all the work of the exploration in as few calls as the buffers
allow: level after level, the firings each row allows, their lookup in the hash table, the
new markings, the hash check of the markings found and the edge arrays, written straight into
the exploration's buffers (no per-firing arrays between steps). It works in batches of a few
thousand firings, so the table probes of a batch run back to back (the memory accesses of
independent probes overlap) while the batch's firings stay in cache. Its counters and limits
are one control array that it reads and updates, so that it goes on where it stopped.

The hash table is open addressing with linear probing (load <= 3/4): one 64-bit word per
slot, so a probe is one memory access: the key's low 32 bits (its fingerprint, 0 replaced by
1) above a 32-bit state index, the slot taken from the key's high bits. Two keys alike in
both are taken for one marking, which the second hash catches. The table keeps no keys: when
it grows (the caller allocates the larger table: kernels allocate nothing, which keeps
their cache loads short), the states' keys are recomputed from their hashes ``H1``.
"""

from __future__ import annotations

import numpy as np

from gspnr_cli import jit

__all__ = ["ALLOW_WAIT", "BOUND", "CHECK", "CHECKPOINT", "CHUNK", "CTL_SIZE", "DONE", "E", "EACH_LEVEL", "FULL",
           "IN_TABLE", "LEVEL", "LEVELS", "LEVEL_END", "LIMIT", "MAX_STATES", "MAX_SWEEPS", "MERGED", "N",
           "N_CHUNK", "OVER_PLACE", "OVER_STATE", "ROOM", "ROW", "ROW_LIMIT", "TOP", "TOP_LIMIT", "TRAPS", "UNSAFE",
           "chunk_firings", "explore_rows", "successors", "table_size"]

# explore_rows' control array ``ctl`` (int64), read on entry and written back on return:
# the next row, the states and edges so far, the states already in the hash table, the end of
# the current level (its last row + 1), the next checkpoint row, the levels started, the states
# at the last checkpoint, rows per chunk (checkpoints within a level), the row before which to
# stop, the most states, the token bound, the most tokens in a place so far and the most
# before the caller must widen a buffer, the first state over the bound (-1: none) and its
# place, whether two markings were merged (a hash collision), allow_wait, whether to stop
# after each level, whether to check for timeless traps once no rows are left, and the
# vanishing markings that check left unsafe
(ROW, N, E, IN_TABLE, LEVEL_END, CHECK, LEVELS, N_CHUNK, CHUNK, ROW_LIMIT, MAX_STATES, BOUND, TOP,
 TOP_LIMIT, OVER_STATE, OVER_PLACE, MERGED, ALLOW_WAIT, EACH_LEVEL, TRAPS, UNSAFE) = range(21)
CTL_SIZE = 21
MAX_SWEEPS = 64  # of the trap check

# explore_rows' return values: why it stopped
DONE = 0  # no rows left (the frontier is empty)
LEVEL = 1  # at a checkpoint that ends a level (progress; or as for CHECKPOINT)
CHECKPOINT = 2  # at a checkpoint within a level: a buffer must widen, or a flag is set
ROOM = 3  # the buffers or the hash table must grow before the next row
LIMIT = 4  # at ``ctl[ROW_LIMIT]``
FULL = 5  # past ``ctl[MAX_STATES]`` states


@jit.kernel
def explore_rows(M, H1, H2, kinds, parent, e_src, e_trans, e_dst, e_mult, e_flag, words, ctl,
                 anchor_ptr, anchor_t, n_in, in_place, in_weight, n_inh, inh_place, inh_weight, no_input,
                 immediate, action, priority, cap, delta_h1, delta_h2, inc_ptr, inc_count, inc_place, inc_add,
                 b_h1, b_h2, b_state, buf_t, buf_d, buf_p):
    """Explore the rows of the markings ``M`` (hashes ``H1``, ``H2``) from ``ctl[ROW]`` on, in
    order, level after level.

    Per row ``r``: ``kinds[r]`` (0 tangible, 1 vanishing, 2 dead) and its firings, sorted by
    flag then transition (sorted once chosen: a row fires fewer than it enables; the enabled
    transitions are those anchored at its marked places,
    ``anchor_t`` by place through ``anchor_ptr``, their other inputs in ``in_place`` /
    ``in_weight`` slots 1.., inhibitors in ``inh_place`` / ``inh_weight``, and those without
    inputs; immediate ones of the top ``priority`` pre-empt timed ones; with
    ``ctl[ALLOW_WAIT]`` a vanishing row with an action and a timed transition enabled also
    offers its timed firings with flag 1). Per firing, edge ``e`` (then ``e + 1``, ...):
    ``e_src`` (the row), ``e_trans``, ``e_mult`` (min(enabling degree, ``cap``)), ``e_flag`` and
    ``e_dst``, the state of the successor, whose hashes are the row's plus the transition's
    (``delta_h1``, ``delta_h2``) and whose table key is its ``h1`` mixed. A key not in ``words``
    is a new state ``n`` (then ``n + 1``, ...): its marking (the row plus the transition's
    ``inc_add``, in ``M``'s dtype, at places ``inc_place[inc_ptr[t]:][:inc_count[t]]``), hashes
    and ``parent`` (its edge) are written. A key found whose ``h2`` differs from the state's
    sets ``ctl[MERGED]`` (two markings merged); the first new marking with a place above
    ``ctl[BOUND]`` is recorded in ``ctl[OVER_STATE]``, ``ctl[OVER_PLACE]``.

    Levels: the rows up to ``ctl[LEVEL_END]`` are the current level; when they are done, the
    states found meanwhile are the next (``ctl[LEVELS]`` counts the levels started). Its rows
    go in chunks of ``ctl[CHUNK]``; at a chunk's end (a checkpoint) the kernel returns when a
    place holds more than ``ctl[TOP_LIMIT]`` tokens (the caller widens a buffer), a flag is set,
    or, with ``ctl[EACH_LEVEL]``, a level ended. It also returns before a row when its firings
    might not fit (``M`` / ``e_src`` capacity), before a batch that might fill ``words`` past
    3/4 (the caller then gives a larger table: see :func:`table_size`), at ``ctl[ROW_LIMIT]``,
    and after a batch that took the states past ``ctl[MAX_STATES]``. Returns why (``DONE``,
    ``LEVEL``, ...); ``ctl`` then holds where it stopped, and a call goes on from there.

    ``words`` (a power of 2 long) holds states ``0 .. ctl[IN_TABLE] - 1``: the states from there
    to ``ctl[N] - 1`` are inserted first (all of them into a new, zeroed table). When no rows are
    left and ``ctl[TRAPS]`` is set, the trap check: the vanishing markings (kind 1) from which
    time can pass are those with a firing of flag 0 to a non-vanishing marking or a wait
    action (a firing of flag 1), then, sweep after sweep over the edges from the last
    (breadth-first numbering puts most successors after their sources, so one sweep settles
    most), those with a firing to such a marking; ``ctl[UNSAFE]`` gets how many are left once a
    sweep changes nothing (0: no timeless trap), or -1 when :data:`MAX_SWEEPS` sweeps did not
    settle it (``H1``'s first bytes hold the flags, one a state: the hashes are no longer
    needed). ``b_*`` are one batch's scratch (``b_h1``, ``b_h2``: the successors' hashes,
    ``b_state`` their states), ``buf_t`` / ``buf_d`` a row's (as long as the transitions),
    ``buf_p`` its marked places (as long as the places)."""
    P = M.shape[1]
    T = len(n_in)
    B = len(b_state)
    cap_s = len(H1)
    cap_e = len(e_src)
    low = np.uint64(0xFFFFFFFF)
    high = np.uint64(0xFFFFFFFF00000000)
    one = np.uint64(1)
    b32 = np.uint64(32)
    c31 = np.uint64(31)
    c29 = np.uint64(29)
    golden = np.uint64(0x9E3779B97F4A7C15)
    r = ctl[ROW]
    n_next = ctl[N]
    e = ctl[E]
    level_end = ctl[LEVEL_END]
    check = ctl[CHECK]
    levels = ctl[LEVELS]
    n_chunk = ctl[N_CHUNK]
    chunk = ctl[CHUNK]
    row_limit = ctl[ROW_LIMIT]
    max_states = ctl[MAX_STATES]
    allow_wait = ctl[ALLOW_WAIT] != 0
    each_level = ctl[EACH_LEVEL] != 0
    bound = np.uint64(ctl[BOUND])
    top = np.uint64(ctl[TOP])
    top_limit = np.uint64(ctl[TOP_LIMIT])
    size = len(words)
    bits = 0
    while (1 << bits) < size:
        bits += 1
    mask = np.uint64(size - 1)
    sh = np.uint64(64 - bits)
    limit = size - size // 4
    for i in range(ctl[IN_TABLE], n_next):  # each at the first free slot from its home (keys are distinct)
        h = H1[i]
        h = h ^ (h >> c31)
        h = h * golden
        k = h ^ (h >> c29)
        fp = k & low
        if fp == 0:
            fp = one
        slot = k >> sh
        while words[slot] != 0:
            slot = (slot + one) & mask
        words[slot] = (fp << b32) | np.uint64(i)
    status = ROOM
    while True:
        if r == check:  # a checkpoint: the end of a chunk of rows (or of a level)
            ended = r == level_end
            if ended:
                if level_end == n_next:
                    status = DONE
                    break
                levels += 1
                level_end = n_next
            check = min(r + chunk, level_end)
            n_chunk = n_next
            if (ended and each_level) or top > top_limit or ctl[OVER_STATE] >= 0 or ctl[MERGED] != 0:
                status = LEVEL if ended else CHECKPOINT
                break
        if r >= row_limit:
            status = LIMIT
            break
        if n_next + B > limit:  # a batch might fill the table past 3/4: the caller gives a larger one
            status = ROOM
            break
        stop = min(check, row_limit)
        nb = 0  # phase 1: the firings of rows r.. into the batch
        r0 = r
        while r < stop and nb + T <= B and n_next + nb + T <= cap_s and e + nb + T <= cap_e:
            n_marked = 0  # the marked places of row r, buf_p[:n_marked] (no branch per place)
            for p in range(P):
                buf_p[n_marked] = p
                n_marked += M[r, p] != 0
            m = 0  # enabled transitions of row r: buf_t[:m], degrees buf_d[:m]
            for j in range(n_marked):
                p = buf_p[j]
                tok = np.int64(M[r, p])
                for a in range(anchor_ptr[p], anchor_ptr[p + 1]):
                    t = anchor_t[a]
                    w = in_weight[0, t]
                    deg = tok if w == 1 else tok // w  # (most arcs weigh 1: no division)
                    for k in range(1, n_in[t]):
                        w = in_weight[k, t]
                        q = np.int64(M[r, in_place[k, t]])
                        if w != 1:
                            q = q // w
                        if q < deg:
                            deg = q
                    for k in range(n_inh[t]):
                        if np.int64(M[r, inh_place[k, t]]) >= inh_weight[k, t]:
                            deg = 0
                    if deg > 0:
                        buf_t[m] = t
                        buf_d[m] = deg
                        m += 1
            for j in range(len(no_input)):
                t = no_input[j]
                deg = 1
                for k in range(n_inh[t]):
                    if np.int64(M[r, inh_place[k, t]]) >= inh_weight[k, t]:
                        deg = 0
                if deg > 0:
                    buf_t[m] = t
                    buf_d[m] = deg
                    m += 1
            vanishing = False
            has_timed = False
            best = 0
            for i in range(m):
                t = buf_t[i]
                if immediate[t]:
                    vanishing = True
                    if priority[t] > best:
                        best = priority[t]
                else:
                    has_timed = True
            kinds[r] = 1 if vanishing else (0 if has_timed else 2)
            has_act = False
            n0 = nb
            for i in range(m):  # the firings of flag 0
                t = buf_t[i]
                if vanishing:
                    ok = immediate[t] and priority[t] == best
                else:
                    ok = not immediate[t]
                if ok:
                    if action[t]:
                        has_act = True
                    e_trans[e + nb] = t
                    e_mult[e + nb] = min(buf_d[i], cap[t])
                    e_flag[e + nb] = 0
                    nb += 1
            if allow_wait and vanishing and has_act and has_timed:
                for i in range(m):  # the wait action's timed firings: flag 1
                    t = buf_t[i]
                    if not immediate[t]:
                        e_trans[e + nb] = t
                        e_mult[e + nb] = min(buf_d[i], cap[t])
                        e_flag[e + nb] = 1
                        nb += 1
            for i in range(n0 + 1, nb):  # insertion sort by transition within each flag (of the few fired)
                t = e_trans[e + i]
                u = e_mult[e + i]
                f = e_flag[e + i]
                j = i - 1
                while j >= n0 and e_flag[e + j] == f and e_trans[e + j] > t:
                    e_trans[e + j + 1] = e_trans[e + j]
                    e_mult[e + j + 1] = e_mult[e + j]
                    j -= 1
                e_trans[e + j + 1] = t
                e_mult[e + j + 1] = u
            for i in range(n0, nb):
                e_src[e + i] = r
                t = e_trans[e + i]
                b_h1[i] = H1[r] + delta_h1[t]
                b_h2[i] = H2[r] + delta_h2[t]
            r += 1
        if r == r0:
            status = ROOM
            break
        nxt = n_next
        acc = np.uint64(0)
        for i in range(nb):  # phase 2: touch the batch's home slots (independent loads, many in flight), then
            h = b_h1[i]
            h = h ^ (h >> c31)
            h = h * golden
            acc ^= words[(h ^ (h >> c29)) >> sh]
        b_state[0] = np.int64(acc & one)  # (keeps the loads; overwritten below)
        for i in range(nb):  # look the batch's keys up, in order (new ones get the next states)
            h = b_h1[i]
            h = h ^ (h >> c31)
            h = h * golden
            k = h ^ (h >> c29)
            fp = k & low
            if fp == 0:
                fp = one
            tag = fp << b32
            slot = k >> sh
            while True:
                w = words[slot]
                if w == 0:
                    words[slot] = tag | np.uint64(n_next)
                    b_state[i] = n_next
                    n_next += 1
                    break
                if (w & high) == tag:
                    b_state[i] = np.int64(w & low)
                    break
                slot = (slot + one) & mask
        for i in range(nb):  # phase 3: new markings, the hash check, the edges
            s = b_state[i]
            if s == nxt:  # new (a state found has a smaller index: it was numbered before)
                nxt += 1
                src = e_src[e]
                t = e_trans[e]
                for p in range(P):
                    M[s, p] = M[src, p]
                for k in range(inc_ptr[t], inc_ptr[t] + inc_count[t]):
                    p = inc_place[k]
                    M[s, p] = M[s, p] + inc_add[k]
                    v = np.uint64(M[s, p])
                    if v > top:
                        top = v
                    if v > bound and ctl[OVER_STATE] < 0:
                        ctl[OVER_STATE] = s
                        ctl[OVER_PLACE] = p
                H1[s] = b_h1[i]
                H2[s] = b_h2[i]
                parent[s] = e
            elif H2[s] != b_h2[i]:
                ctl[MERGED] = 1
            e_dst[e] = s
            e += 1
        if n_next > max_states:
            status = FULL
            break
    ctl[ROW] = r
    ctl[N] = n_next
    ctl[E] = e
    ctl[IN_TABLE] = n_next
    ctl[LEVEL_END] = level_end
    ctl[CHECK] = check
    ctl[LEVELS] = levels
    ctl[N_CHUNK] = n_chunk
    ctl[TOP] = np.int64(top)
    if status == DONE and ctl[TRAPS] != 0:  # the trap check (see above): safe[s] = 1 when time can pass
        safe = H1.view(np.uint8)  # (one byte a state: the flags stay in cache)
        left = 0
        for s in range(n_next):
            safe[s] = 0
            left += kinds[s] == 1
        for i in range(e):
            s = e_src[i]
            if kinds[s] == 1 and safe[s] == 0 and (e_flag[i] == 1 or kinds[e_dst[i]] != 1):
                safe[s] = 1
                left -= 1
        sweeps = 0
        changed = True
        while left > 0 and changed and sweeps < MAX_SWEEPS:
            sweeps += 1
            changed = False
            for i in range(e - 1, -1, -1):
                s = e_src[i]
                if e_flag[i] == 0 and kinds[s] == 1 and safe[s] == 0 and safe[e_dst[i]] != 0:
                    safe[s] = 1
                    left -= 1
                    changed = True
        ctl[UNSAFE] = -1 if left > 0 and changed else left
    return status


def table_size(n: int, batch: int, size: int = 0) -> int:
    """The hash table size :func:`explore_rows` needs to go on from ``n`` states with batches of
    up to ``batch`` firings: ``size`` if a batch fits below 3/4 load, else the smallest power
    of 2 (at least 2**16, doubling ``size``) where it does."""
    if n + batch <= size - size // 4:
        return size
    size = max(size, 1 << 16)
    while n + batch > size - size // 4:
        size *= 2
    return size


def chunk_firings(M, H1, H2, anchor_ptr, anchor_t, no_input, n_in, in_place, in_weight, n_inh, inh_place, inh_weight,
                  immediate, action, priority, cap, delta_h1, delta_h2, allow_wait):
    """What :func:`explore_rows` computes for the rows ``M`` (hashes ``H1``, ``H2``) before it
    looks their successors up, by numpy over all the rows at once (for explorations too small
    to pay numba's start): per row its kind, and per firing, in the kernel's order (by row,
    then flag, then transition), its row, transition, multiplicity, flag and its successor's
    hashes. The same rules on the same candidates: the transitions anchored at a row's marked
    places (``anchor_t`` through ``anchor_ptr``) and those without inputs (``no_input``); the
    enabling degree is the least ``M[p] // w`` over a transition's input slots (1 without
    inputs), 0 when an inhibitor place holds at least its weight; immediate transitions of the
    top ``priority`` pre-empt timed ones; with ``allow_wait`` a vanishing row with an action and
    a timed transition enabled also fires its timed ones with flag 1. Its arrays are one entry
    per candidate (a marked place's anchored transitions), not rows x transitions."""
    f, T = M.shape[0], len(n_in)
    rr, pp = np.nonzero(M)
    cnt = anchor_ptr[pp + 1] - anchor_ptr[pp]
    row = np.repeat(rr, cnt)
    t = anchor_t[np.repeat(anchor_ptr[pp] - np.cumsum(cnt) + cnt, cnt) + np.arange(int(cnt.sum()))]
    if len(no_input):
        row, t = np.r_[row, np.repeat(np.arange(f), len(no_input))], np.r_[t, np.tile(no_input, f)]
    deg = np.ones(len(t), dtype=np.int64)  # (no inputs: 1)
    for k in range(in_place.shape[0]):
        idx = np.flatnonzero(k < n_in[t])
        q = M[row[idx], in_place[k, t[idx]]].astype(np.int64)
        w = in_weight[k, t[idx]]
        heavy = np.flatnonzero(w != 1)
        q[heavy] //= w[heavy]
        deg[idx] = q if k == 0 else np.minimum(deg[idx], q)
    for k in range(inh_place.shape[0]):
        idx = np.flatnonzero(k < n_inh[t])
        deg[idx[M[row[idx], inh_place[k, t[idx]]] >= inh_weight[k, t[idx]]]] = 0
    on = np.flatnonzero(deg > 0)
    on = on[np.argsort(row[on] * T + t[on], kind="stable")]  # by row, then transition
    row, t, deg = row[on], t[on], deg[on]
    imm = immediate[t]
    vanishing, has_timed = np.zeros(f, dtype=bool), np.zeros(f, dtype=bool)
    vanishing[row[imm]] = True
    has_timed[row[~imm]] = True
    best = np.zeros(f, dtype=np.int64)
    np.maximum.at(best, row[imm], priority[t[imm]])
    kinds = np.where(vanishing, 1, np.where(has_timed, 0, 2)).astype(np.uint8)
    fire = np.where(vanishing[row], imm & (priority[t] == best[row]), ~imm)
    rows, trans, d = row[fire], t[fire], deg[fire]
    flag = np.zeros(len(rows), dtype=np.uint8)
    if allow_wait:
        has_act = np.zeros(f, dtype=bool)
        has_act[rows[action[trans]]] = True
        wait = ~imm & (vanishing & has_timed & has_act)[row]
        ones = np.ones(int(wait.sum()), dtype=np.uint8)
        order = np.argsort(np.r_[rows, row[wait]] * 2 + np.r_[flag, ones], kind="stable")
        rows, trans, d = np.r_[rows, row[wait]][order], np.r_[trans, t[wait]][order], np.r_[d, deg[wait]][order]
        flag = np.r_[flag, ones][order]
    mult = np.minimum(d, cap[trans])
    return kinds, rows, trans, mult, flag, H1[rows] + delta_h1[trans], H2[rows] + delta_h2[trans]


def successors(M, trans, inc_ptr, inc_count, inc_place, inc_value):
    """The markings ``M[i] + incidence[trans[i]]`` (int64; the incidence by transition as in
    :func:`explore_rows`: places ``inc_place[inc_ptr[t]:][:inc_count[t]]``, values ``inc_value``)."""
    out = M.astype(np.int64)
    count = inc_count[trans]
    at = np.repeat(inc_ptr[trans] - np.cumsum(count) + count, count) + np.arange(int(count.sum()))
    out[np.repeat(np.arange(len(trans)), count), inc_place[at]] += inc_value[at]
    return out
