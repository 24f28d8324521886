"""An independent cross-check of :mod:`gspnr_cli.planning.solvers` with the Storm model checker.

Optional: needs ``stormpy`` (``pip install '.[storm]'``; written against the stormpy 2.0 API:
``stormpy.models``, ``stormpy.datastructures``, ``stormpy.developer``), which is imported
lazily inside the functions, so this module imports without it. ``python -m
gspnr_cli.interop.storm MODEL [--gamma G] [--minimize] [--method M]`` times Storm and our
discounted solver on one model.

:func:`to_storm` copies an :class:`~gspnr_cli.planning.mdp.MDP` into a Storm sparse MDP (built with
``SparseMatrixBuilder``, one row group per MDP state, rows = its choices in our order, so
Storm's local choice ``k`` of state ``s`` is our row ``row_start[s] + k``), labels state 0
``init`` and attaches the per-choice rewards as a state-action reward model ``"r"``.
:func:`to_storm_ma` builds the matching Markov automaton (below).

The ``storm_*`` functions return ``(values per state, seconds of Storm's model checking)``;
:func:`check` also returns Storm's scheduler as row indices of our ``P``. Storm runs with a
sound environment (``force_soundness``: sound value-iteration variants whose stopping
criterion bounds the error) and a relative precision of ``precision`` (default 1e-10).

Objectives and their Storm properties:

- discounted: ``R{"r"}max=? [ Cdiscount=gamma ]`` on the MDP (discount per MDP step, as ours);
- total: ``R{"r"}max=? [ C ]`` on the MDP (``inf`` where a policy earns unboundedly); Storm
  needs non-negative rewards, so :func:`storm_total` negates non-positive ones (and refuses
  mixed signs);
- average: ours is long-run reward per unit of MODEL time, where a choice takes
  ``mdp.duration`` (``1/eta`` for uniformized timed steps and dead-state stays, 0 for
  immediate choices). Storm's ``LRA`` on an MDP is per step, a different quantity. So the
  average is checked as ``R{"r"}max=? [ LRA ]`` on a Markov automaton with the same states,
  choices and probabilities: every state with a timed choice (tangible markings, wait copies,
  dead markings; these have exactly one choice) is Markovian with exit rate ``eta``, all
  others are probabilistic (instantaneous) states. This is exact, not an approximation: a
  Markovian state's expected sojourn is ``1/eta``, its uniformized self loop included, which
  is our duration, and Storm counts a Markovian choice's action reward once per jump, i.e.
  ``reward * eta`` per unit of time, which is ours (``reward = rate-per-time / eta``);
  immediate choices earn their reward instantaneously, as ours. Storm's long-run average of
  an MA is then reward per unit of time, our quantity. (The alternative, checking that
  Storm's per-step LRA of ``r - g * duration`` is 0, only tests ``g`` inside end components,
  not its mix at transient states.) MDPs with Zeno behaviour (an end component of immediate
  choices) get no MA: :func:`to_storm_ma` raises :class:`ValueError`.

Storm's LRA precision is not part of its Python ``Environment``; it is a global Storm setting
(``--lra:precision``), which Storm lets a process set once: the first call of
:func:`storm_average` (or :func:`check` on an MA) sets it to ``LRA_PRECISION``, with the
absolute stopping criterion (``--lra:absolute``): with Storm's default relative criterion,
its LRA value iteration did not terminate (> 2 min) on the 86-state cleaning MA for ``min``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from gspnr_cli.planning.mdp import MDP

__all__ = ["REWARD_MODEL", "DEFAULT_PRECISION", "LRA_PRECISION", "StormResult", "to_storm", "markovian_states",
           "zeno_end_component", "to_storm_ma", "environment", "check", "discounted_formula", "total_formula",
           "average_formula", "storm_discounted", "storm_total", "storm_average", "main"]

REWARD_MODEL = "r"
DEFAULT_PRECISION = 1e-10
LRA_PRECISION = 1e-10
_lra_configured = False


@dataclass(frozen=True, eq=False)
class StormResult:
    values: np.ndarray  # per MDP state
    seconds: float  # Storm's model checking only (not the conversion)
    choice: np.ndarray | None  # per MDP state: a row of mdp.P (Storm's scheduler), if asked for


def _matrix(mdp: MDP):
    from stormpy import datastructures as ds

    P = mdp.P.tocsr()
    P.sort_indices()  # the builder takes entries row by row, columns ascending
    rows = np.repeat(np.arange(P.shape[0], dtype=np.int64), np.diff(P.indptr))
    builder = ds.SparseMatrixBuilder[float](rows=mdp.n_choices, columns=mdp.n_states, entries=int(P.nnz),
                                            force_dimensions=True, has_custom_row_grouping=True,
                                            row_groups=mdp.n_states)
    builder.add_next_values(rows.tolist(), P.indices.astype(np.int64).tolist(), P.data.astype(np.float64).tolist(),
                            mdp.row_start[:-1].astype(np.int64).tolist())
    matrix = builder.build(mdp.n_choices, mdp.n_states, mdp.n_states)
    assert matrix.nr_rows == mdp.n_choices and matrix.nr_columns == mdp.n_states
    return matrix


def _components(mdp: MDP, reward: np.ndarray | None = None):
    from stormpy import models

    reward = mdp.reward if reward is None else reward
    labeling = models.StateLabeling(mdp.n_states)
    labeling.add_label("init")
    labeling.add_label_to_state("init", 0)
    rewards = models.SparseRewardModel[float](optional_state_action_reward_vector=np.asarray(reward, dtype=np.float64).tolist())
    return models.SparseModelComponents[float](transition_matrix=_matrix(mdp), state_labeling=labeling,
                                               reward_models={REWARD_MODEL: rewards})


def to_storm(mdp: MDP, reward: np.ndarray | None = None):
    """The MDP as a ``stormpy`` sparse MDP (state 0 initial, reward model ``"r"``: ``mdp.reward``
    unless ``reward`` per choice is given)."""
    from stormpy import models

    return models.SparseMdp[float](_components(mdp, reward))


def markovian_states(mdp: MDP) -> np.ndarray:
    """States whose (single) choice takes time: Markovian in :func:`to_storm_ma`."""
    timed = np.zeros(mdp.n_states, dtype=bool)
    timed[mdp.choice_state[mdp.timed]] = True
    groups = np.diff(mdp.row_start)
    if (groups[timed] != 1).any():  # build_mdp never mixes timed and immediate choices
        raise ValueError("a state mixes timed and immediate choices; no Markov automaton for it")
    return timed


def zeno_end_component(mdp: MDP) -> bool:
    """Whether immediate choices alone (duration 0) form an end component: a loop the robots
    can keep forever without time passing (Zeno behaviour)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    cs = mdp.choice_state
    coo = mdp.P.tocoo()
    alive = ~mdp.timed
    while alive.any():
        keep = alive[coo.row]
        g = sp.csr_matrix((np.ones(int(keep.sum())), (cs[coo.row[keep]], coo.col[keep])),
                          shape=(mdp.n_states, mdp.n_states))
        _, label = connected_components(g, directed=True, connection="strong")
        has = np.zeros(mdp.n_states, dtype=bool)
        has[cs[alive]] = True
        leaves = (label[coo.col] != label[cs[coo.row]]) | ~has[coo.col]
        bad = np.zeros(mdp.n_choices, dtype=bool)
        bad[coo.row[leaves]] = True
        if not (alive & bad).any():
            return True
        alive &= ~bad
    return False


def to_storm_ma(mdp: MDP):
    """The MDP as a Markov automaton: timed states Markovian with exit rate ``eta`` (module doc).

    Raises :class:`ValueError` on Zeno behaviour (:func:`zeno_end_component`): Storm's
    long-run average refuses such automata, but not reliably (it crashed with a segmentation
    fault on a 3-state one in the environment of :func:`environment`, and answered 0 on
    automata without Markovian states), so they are never handed to it.
    """
    from stormpy import datastructures as ds
    from stormpy import models

    timed = markovian_states(mdp)
    if zeno_end_component(mdp):
        raise ValueError("Zeno behaviour: an end component of immediate choices, where no time "
                         "passes; Storm's long-run average of Markov automata does not support it")
    components = _components(mdp)
    components.markovian_states = ds.BitVector(mdp.n_states, np.flatnonzero(timed).tolist())
    components.exit_rates = np.where(timed, mdp.eta, 0.0).tolist()
    return models.SparseMA[float](components)


def _rational(x: float):
    import stormpy

    f = Fraction(x).limit_denominator(10**18)
    return stormpy.Rational(f"{f.numerator}/{f.denominator}")


def _configure_lra() -> None:
    global _lra_configured
    if _lra_configured:
        return
    from stormpy import developer

    try:
        developer.set_from_exploded_string(["--lra:precision", repr(float(LRA_PRECISION)), "--lra:absolute"])
    except RuntimeError as e:  # set already in this process (Storm allows it once)
        if "set multiple times" not in str(e):
            raise
    _lra_configured = True


def environment(precision: float = DEFAULT_PRECISION, absolute: bool = False):
    """A sound Storm environment with min-max and linear-equation precision ``precision``
    (relative, or absolute with ``absolute``: the guarantee of our ``epsilon``)."""
    from stormpy import developer

    env = developer.EnvironmentBuilder.build_environment()  # from Storm's settings: picks up --lra:*
    solver = env.solver()
    solver.force_soundness = True
    for part in (solver.min_max(), solver.native()):
        part.precision = _rational(precision)
        part.relative_termination_criterion = not absolute
    return env


def check(model, formula: str, n_states: int, row_start: np.ndarray | None = None,
          precision: float = DEFAULT_PRECISION, absolute: bool = False) -> StormResult:
    """Model check ``formula`` on a Storm model; with ``row_start``, also Storm's scheduler."""
    import stormpy
    from stormpy import models

    if isinstance(model, models.SparseMA[float]):
        _configure_lra()
    env = environment(precision, absolute)
    prop = stormpy.parse_properties(formula)[0]
    want_scheduler = row_start is not None
    t0 = time.perf_counter()
    result = stormpy.model_checking(model, prop, extract_scheduler=want_scheduler, environment=env)
    seconds = time.perf_counter() - t0
    values = np.asarray(result.get_value_vector(), dtype=np.float64)
    assert values.shape == (n_states,)
    choice = None
    if want_scheduler:
        scheduler = result.get_scheduler()
        local = np.array([scheduler.get_choice(s).get_deterministic_choice() for s in range(n_states)],
                         dtype=np.int64)
        choice = row_start[:-1] + local
    return StormResult(values, seconds, choice)


def _direction(maximize: bool) -> str:
    return "max" if maximize else "min"


def discounted_formula(gamma: float, maximize: bool = True) -> str:
    return f'R{{"{REWARD_MODEL}"}}{_direction(maximize)}=? [ Cdiscount={float(gamma)!r} ]'


def total_formula(maximize: bool = True) -> str:
    return f'R{{"{REWARD_MODEL}"}}{_direction(maximize)}=? [ C ]'


def average_formula(maximize: bool = True) -> str:
    return f'R{{"{REWARD_MODEL}"}}{_direction(maximize)}=? [ LRA ]'


def storm_discounted(mdp: MDP, gamma: float = 0.99, maximize: bool = True,
                     precision: float = DEFAULT_PRECISION, absolute: bool = False) -> tuple[np.ndarray, float]:
    """Storm's optimal discounted values (discount ``gamma`` per MDP step) and its solve time."""
    r = check(to_storm(mdp), discounted_formula(gamma, maximize), mdp.n_states, precision=precision,
              absolute=absolute)
    return r.values, r.seconds


def storm_total(mdp: MDP, maximize: bool = True, precision: float = DEFAULT_PRECISION) -> tuple[np.ndarray, float]:
    """Storm's optimal expected total reward (``inf``/``-inf`` where unbounded) and its solve time.

    Storm's total-reward computation for MDPs refuses negative rewards. When no reward is
    positive, the rewards are negated and the direction flipped (``min r = -max(-r)``); with
    rewards of both signs this raises :class:`NotImplementedError`.
    """
    if (mdp.reward >= 0).all():
        r = check(to_storm(mdp), total_formula(maximize), mdp.n_states, precision=precision)
        return r.values, r.seconds
    if (mdp.reward <= 0).all():
        r = check(to_storm(mdp, -mdp.reward), total_formula(not maximize), mdp.n_states, precision=precision)
        return -r.values, r.seconds
    raise NotImplementedError("Storm's total reward on MDPs needs rewards of one sign")


def storm_average(mdp: MDP, maximize: bool = True, precision: float = DEFAULT_PRECISION) -> tuple[np.ndarray, float]:
    """Storm's optimal long-run reward per unit of model time (on :func:`to_storm_ma`) and its solve time."""
    r = check(to_storm_ma(mdp), average_formula(maximize), mdp.n_states, precision=precision)
    return r.values, r.seconds


def main(argv: list[str] | None = None) -> None:
    """``python -m gspnr_cli.interop.storm MODEL``: Storm's and our solve times (discounted or average)."""
    import argparse

    from gspnr_cli.io import load_net
    from gspnr_cli.planning.mdp import build_mdp
    from gspnr_cli.planning.reachability import explore
    from gspnr_cli.planning.solvers import METHODS, solve_average, solve_discounted

    ap = argparse.ArgumentParser(prog="python -m gspnr_cli.interop.storm", description=main.__doc__)
    ap.add_argument("model")
    ap.add_argument("--objective", choices=("discounted", "average"), default="discounted")
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--epsilon", type=float, default=1e-6, help="our value-iteration bound")
    ap.add_argument("--minimize", action="store_true")
    ap.add_argument("--allow-wait", action="store_true")
    ap.add_argument("--method", choices=METHODS, default="value-iteration")
    a = ap.parse_args(argv)
    import stormpy  # noqa: F401  (imported before timing anything)

    mdp = build_mdp(explore(load_net(a.model), allow_wait=a.allow_wait))
    print(f"{a.model}: {mdp.n_states} states, {mdp.n_choices} choices, {mdp.P.nnz} transitions")
    t0 = time.perf_counter()
    average = a.objective == "average"
    model = to_storm_ma(mdp) if average else to_storm(mdp)
    convert = time.perf_counter() - t0
    formula = average_formula(not a.minimize) if average else discounted_formula(a.gamma, not a.minimize)
    storm = check(model, formula, mdp.n_states)
    t0 = time.perf_counter()
    if average:
        ours = solve_average(mdp, epsilon=a.epsilon, maximize=not a.minimize, method=a.method)
    else:
        ours = solve_discounted(mdp, gamma=a.gamma, epsilon=a.epsilon, maximize=not a.minimize, method=a.method)
    mine = time.perf_counter() - t0
    diff = float(np.max(np.abs(ours.values - storm.values)))
    print(f"Storm (sound, rel. precision {DEFAULT_PRECISION:g}): {storm.seconds:.3f} s model checking "
          f"(+ {convert:.3f} s conversion)")
    print(f"ours ({a.method}, epsilon {a.epsilon:g}): {mine:.3f} s, {ours.iterations} iterations")
    print(f"value at the initial state: Storm {storm.values[0]:.10g}, ours {ours.values[0]:.10g}; "
          f"max |difference| {diff:.3g}")


if __name__ == "__main__":
    main()
