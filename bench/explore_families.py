"""Extra model shapes for the exploration / MDP-build benchmarks (issue 12: speed on every family).

``fms_net(n)``: a flexible-manufacturing-like net (after Ciardo's FMS benchmark) with ``n``
parts of each of three types, so places hold many tokens: machines with finite servers,
loading actions, a random inspection switch (pass / rework), rework of higher priority,
an assembly with arc weight 2, an inhibitor arc (no loading of type 3 while 2 or more parts
wait for rework), and rewards on many places (per token and per marked place).

``parallel_net(k, size)``: ``k`` independent small cyclic nets side by side (each a ring of
``size`` places with one token that moves by a timed step or an action), so markings are the
product of the components: many places, few tokens, wide frontiers.

``python bench/explore_families.py [fms N | parallel K SIZE]`` prints the marking count.
"""

from __future__ import annotations

from gspnr_cli.model.net import ArcDef, Net, PlaceDef, TransitionDef, build_net


def fms_net(n: int) -> Net:
    places, trans, arcs = [], [], []
    pr, prt, tr = {}, {}, {}

    def place(name: str, tokens: int = 0) -> None:
        places.append(PlaceDef(name, tokens))

    def t(name: str, kind: str, ins=(), outs=(), inh=(), **kw) -> None:
        trans.append(TransitionDef(name, kind, **kw))
        arcs.extend(ArcDef(p, name, "in", w) for p, w in ins)
        arcs.extend(ArcDef(p, name, "out", w) for p, w in outs)
        arcs.extend(ArcDef(p, name, "inhibitor", w) for p, w in inh)

    for k in (1, 2, 3):
        place(f"P{k}", n)
        for s in ("wM", "M", "d", "s", "re"):
            place(f"P{k}{s}")
        place(f"M{k}", 1 + k % 2)  # machines: 2, 1, 2
        t(f"tp{k}", "timed", [(f"P{k}", 1)], [(f"P{k}wM", 1)], rate=0.2 * k, servers=0)
        t(f"load{k}", "action", [(f"P{k}wM", 1), (f"M{k}", 1)], [(f"P{k}M", 1)],
          inh=[("P1re", 2)] if k == 3 else ())
        t(f"skip{k}", "action", [(f"P{k}wM", 1)], [(f"P{k}s", 1)])
        t(f"work{k}", "timed", [(f"P{k}M", 1)], [(f"M{k}", 1), (f"P{k}d", 1)], rate=1.0 / k, servers=2)
        t(f"pass{k}", "random", [(f"P{k}d", 1)], [(f"P{k}s", 1)], weight=0.8)
        t(f"fail{k}", "random", [(f"P{k}d", 1)], [(f"P{k}re", 1)], weight=0.2)
        t(f"rework{k}", "action", [(f"P{k}re", 1)], [(f"P{k}wM", 1)], priority=2)
        pr[f"P{k}M"] = 0.5 * k
        prt[f"P{k}wM"] = -0.1 * k
        prt[f"P{k}s"] = 0.05
        tr[f"work{k}"] = 1.0 + k
    place("P12")
    t("assemble", "timed", [("P1s", 2), ("P2s", 1)], [("P12", 1)], rate=0.7, servers=1)
    t("ship12", "timed", [("P12", 1)], [("P1", 2), ("P2", 1)], rate=0.3, servers=3)
    t("ship3", "timed", [("P3s", 1)], [("P3", 1)], rate=0.4, servers=0)
    t("ship1", "timed", [("P1s", 1)], [("P1", 1)], rate=0.05, servers=1)
    t("ship2", "timed", [("P2s", 1)], [("P2", 1)], rate=0.05, servers=1)
    pr["P12"] = 2.0
    return build_net(places, trans, arcs, place_rewards=pr, place_rewards_per_token=prt,
                     transition_rewards=tr, name=f"fms{n}")


def parallel_net(k: int, size: int) -> Net:
    places, trans, arcs = [], [], []
    pr = {}
    for c in range(k):
        for i in range(size):
            places.append(PlaceDef(f"C{c:02d}_{i}", 1 if i == 0 else 0))
            pr[f"C{c:02d}_{i}"] = (c + i) % 3 - 0.5
        for i in range(size):
            a, b = f"C{c:02d}_{i}", f"C{c:02d}_{(i + 1) % size}"
            kind = "action" if (c + i) % 4 == 0 else "timed"
            name = f"T{c:02d}_{i}"
            trans.append(TransitionDef(name, kind, rate=0.5 + 0.1 * ((c * 7 + i) % 5)) if kind == "timed"
                         else TransitionDef(name, kind))
            arcs += [ArcDef(a, name, "in"), ArcDef(b, name, "out")]
    return build_net(places, trans, arcs, place_rewards=pr, name=f"parallel{k}x{size}")


if __name__ == "__main__":
    import sys

    from gspnr_cli.planning.reachability import explore

    net = fms_net(int(sys.argv[2])) if sys.argv[1] == "fms" else parallel_net(int(sys.argv[2]), int(sys.argv[3]))
    ss = explore(net)
    print(f"{net.name}: {net.n_places} places, {net.n_transitions} transitions, {ss.counts()}")
