"""What several test modules share: a builder of small nets from tuples and the hypothesis
strategy of random nets (every kind of transition, servers, priorities, inhibitor arcs and
rewards) that the brute-force references are compared on."""

from __future__ import annotations

from hypothesis import strategies as st

from gspnr_cli.model.net import ArcDef, PlaceDef, TransitionDef, build_net


def net_of(places, transitions, arcs, **rewards):
    return build_net([PlaceDef(n, k) for n, k in places],
                     [TransitionDef(*t) if isinstance(t, tuple) else t for t in transitions],
                     [ArcDef(*a) for a in arcs], **rewards)


@st.composite
def random_nets(draw):
    P = draw(st.integers(2, 5))
    T = draw(st.integers(1, 6))
    places = [(f"p{i}", draw(st.integers(0, 2))) for i in range(P)]
    trans, arcs = [], []
    for j in range(T):
        kind = draw(st.sampled_from(["action", "random", "timed"]))
        name = f"t{j}"
        if kind == "timed":
            servers = draw(st.sampled_from([0, 1, 2]))
            trans.append(TransitionDef(name, "timed", rate=draw(st.sampled_from([0.5, 1.0, 2.0, 3.0])),
                                       servers=servers))
        else:
            trans.append(TransitionDef(name, kind, weight=draw(st.sampled_from([1.0, 2.0]))
                                       if kind == "random" else None, priority=draw(st.integers(1, 2))))
        ins = draw(st.lists(st.integers(0, P - 1), min_size=1, max_size=2, unique=True))
        outs = draw(st.lists(st.integers(0, P - 1), min_size=0, max_size=2, unique=True))
        for p in ins:
            arcs.append((f"p{p}", name, "in", draw(st.integers(1, 2))))
        for p in outs:
            arcs.append((f"p{p}", name, "out", draw(st.integers(1, 2))))
        if draw(st.booleans()) and draw(st.booleans()):
            p = draw(st.integers(0, P - 1))
            arcs.append((f"p{p}", name, "inhibitor", draw(st.integers(1, 2))))
    prew = {f"p{draw(st.integers(0, P - 1))}": draw(st.sampled_from([-1.0, 0.5, 2.0]))}
    trew = {f"t{draw(st.integers(0, T - 1))}": draw(st.sampled_from([-3.0, 1.0, 5.0]))}
    return net_of(places, trans, arcs, place_rewards=prew, transition_rewards=trew)
