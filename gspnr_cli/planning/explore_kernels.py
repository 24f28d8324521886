"""Compiled loops of the state-space exploration (:mod:`gspnr_cli.jit` kernels).

The hash table of :class:`gspnr_cli.planning.reachability._Table` is probed key by key in
one fused loop: a vectorized version needs several passes (gather, claim, re-read, compact)
per probing round and a table four times the keys it holds; one loop needs a single probe
per key on average and a table only twice as large.
"""

from __future__ import annotations

import numpy as np

from gspnr_cli import jit


@jit.kernel
def table_resolve(words, shift, keys, start, n_next, limit, state, new, n_new):
    """Look up (or insert) ``keys[start:]`` in the open-addressing table ``words`` (linear
    probing; slot = key >> ``shift``; a word is the key's low 32 bits, 0 replaced by 1, above
    a 32-bit state index). A key not found gets state ``n_next`` (then ``n_next + 1``, ...) and
    its batch index is written to ``new[n_new]``, ``new[n_new + 1]``, ... Stops before a key
    when ``n_next`` reaches ``limit`` (the caller grows the table and calls again from there).
    Writes ``state[i]`` for every key handled; returns ``(next key, n_next, n_new)``."""
    low = np.uint64(0xFFFFFFFF)
    high = np.uint64(0xFFFFFFFF00000000)
    mask = np.uint64(len(words) - 1)
    sh = np.uint64(shift)
    one = np.uint64(1)
    b32 = np.uint64(32)
    i = start
    n = len(keys)
    while i < n and n_next < limit:
        k = keys[i]
        fp = k & low
        if fp == 0:
            fp = one
        tag = fp << b32
        slot = k >> sh
        while True:
            w = words[slot]
            if w == 0:
                words[slot] = tag | np.uint64(n_next)
                state[i] = n_next
                new[n_new] = i
                n_new += 1
                n_next += 1
                break
            if (w & high) == tag:
                state[i] = np.int64(w & low)
                break
            slot = (slot + one) & mask
        i += 1
    return i, n_next, n_new


@jit.kernel
def table_insert(words, shift, keys):
    """Insert distinct ``keys`` into an empty table ``words`` with values 0, 1, ... (their
    positions): each at the first free slot from its home, no comparison of keys (a rehash)."""
    low = np.uint64(0xFFFFFFFF)
    mask = np.uint64(len(words) - 1)
    sh = np.uint64(shift)
    one = np.uint64(1)
    b32 = np.uint64(32)
    for i in range(len(keys)):
        k = keys[i]
        fp = k & low
        if fp == 0:
            fp = one
        slot = k >> sh
        while words[slot] != 0:
            slot = (slot + one) & mask
        words[slot] = (fp << b32) | np.uint64(i)


@jit.kernel
def successors(F, F1, F2, start, anchor_ptr, anchor_t, n_in, in_place, in_weight, n_inh, inh_place,
               inh_weight, no_input, immediate, action, priority, cap, delta_h1, delta_h2, allow_wait,
               out0, kind, rows, ts, mult, flags, h1, h2, key, buf_t, buf_d):
    """The firings the GSPN rules allow in markings ``F[start:]`` (hashes ``F1``, ``F2``), row
    by row: ``kind[row]`` (0 tangible, 1 vanishing, 2 dead) and, per firing, sorted by row,
    flag, transition: ``rows``, ``ts``, ``mult`` (min(enabling degree, ``cap``)), ``flags``
    (1: a timed firing offered by the wait action, with ``allow_wait``), the successor's
    hashes ``h1``, ``h2`` (parent's plus the transition's) and its table key (``h1`` mixed).
    The enabled transitions of a row are those anchored at its marked places (``anchor_t``
    by place through ``anchor_ptr``; their other inputs in ``in_place``/``in_weight`` slots
    1.., inhibitors in ``inh_place``/``inh_weight``) and those without inputs. Stops before a
    row whose firings might not fit in the outputs (from ``out0`` on); returns ``(next row,
    end of the firings written)``. ``priority``: zeros when all immediate transitions share
    one (then every enabled immediate one fires)."""
    n, P = F.shape
    T = len(n_in)
    room = len(rows)
    c31 = np.uint64(31)
    c29 = np.uint64(29)
    golden = np.uint64(0x9E3779B97F4A7C15)
    out = out0
    r = start
    while r < n:
        if out + T > room:
            break
        m = 0  # enabled transitions of row r: buf_t[:m], degrees buf_d[:m]
        for p in range(P):
            tok = np.int64(F[r, p])
            if tok == 0:
                continue
            for a in range(anchor_ptr[p], anchor_ptr[p + 1]):
                t = anchor_t[a]
                deg = tok // in_weight[0, t]
                for k in range(1, n_in[t]):
                    q = np.int64(F[r, in_place[k, t]]) // in_weight[k, t]
                    if q < deg:
                        deg = q
                for k in range(n_inh[t]):
                    if np.int64(F[r, inh_place[k, t]]) >= inh_weight[k, t]:
                        deg = 0
                if deg > 0:
                    buf_t[m] = t
                    buf_d[m] = deg
                    m += 1
        for j in range(len(no_input)):
            t = no_input[j]
            deg = 1
            for k in range(n_inh[t]):
                if np.int64(F[r, inh_place[k, t]]) >= inh_weight[k, t]:
                    deg = 0
            if deg > 0:
                buf_t[m] = t
                buf_d[m] = deg
                m += 1
        for i in range(1, m):  # insertion sort by transition (rows list few)
            t = buf_t[i]
            d = buf_d[i]
            j = i - 1
            while j >= 0 and buf_t[j] > t:
                buf_t[j + 1] = buf_t[j]
                buf_d[j + 1] = buf_d[j]
                j -= 1
            buf_t[j + 1] = t
            buf_d[j + 1] = d
        vanishing = False
        has_timed = False
        top = 0
        for i in range(m):
            t = buf_t[i]
            if immediate[t]:
                vanishing = True
                if priority[t] > top:
                    top = priority[t]
            else:
                has_timed = True
        kind[r] = 1 if vanishing else (0 if has_timed else 2)
        has_act = False
        for i in range(m):  # the firings of flag 0
            t = buf_t[i]
            if vanishing:
                ok = immediate[t] and priority[t] == top
            else:
                ok = not immediate[t]
            if ok:
                if action[t]:
                    has_act = True
                rows[out] = r
                ts[out] = t
                mult[out] = min(buf_d[i], cap[t])
                flags[out] = 0
                out += 1
        if allow_wait and vanishing and has_act and has_timed:
            for i in range(m):  # the wait action's timed firings: flag 1
                t = buf_t[i]
                if not immediate[t]:
                    rows[out] = r
                    ts[out] = t
                    mult[out] = min(buf_d[i], cap[t])
                    flags[out] = 1
                    out += 1
        r += 1
    for i in range(out0, out):
        h = F1[rows[i]] + delta_h1[ts[i]]
        h1[i] = h
        h2[i] = F2[rows[i]] + delta_h2[ts[i]]
        h = h ^ (h >> c31)
        h = h * golden
        key[i] = h ^ (h >> c29)
    return r, out
