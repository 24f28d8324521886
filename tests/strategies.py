"""What several test modules share: a builder of small nets from tuples, the hypothesis
strategy of random nets (every kind of transition, servers, priorities, inhibitor arcs and
rewards) that the brute-force references are compared on, and their exploration, where a
refusal is checked to be one of the expected ones and recorded, never skipped in silence."""

from __future__ import annotations

from hypothesis import event
from hypothesis import strategies as st

from gspnr_cli.errors import GspnrError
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


def refusal(e: GspnrError) -> str | None:
    """Which expected refusal of exploration ``e`` is: ``max_states`` (too many markings),
    ``token_bound`` (a place over the bound: the net looks unbounded) or ``timeless trap``;
    None for any other error."""
    from gspnr_cli.planning.reachability import StateLimitError

    if isinstance(e, StateLimitError):
        return "max_states"
    if "token_bound" in getattr(e, "parameters", ()):
        return "token_bound"
    if e.message.startswith("timeless trap:"):
        return "timeless trap"
    return None


def explore_or_refused(net, **limits):
    """``explore(net, **limits)``, or None when it refuses the net for one of the expected
    reasons (:func:`refusal`), recorded as a hypothesis event (the statistics show how many
    examples were refused, and why); any other error fails the test."""
    from gspnr_cli.planning.reachability import explore

    try:
        return explore(net, **limits)
    except GspnrError as e:
        why = refusal(e)
        assert why is not None, f"exploration refused the net for an unexpected reason: {e}"
        event(f"explore refused: {why}")
        return None
