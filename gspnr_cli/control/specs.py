"""Policy specs on the command line -> controllers on the MDP they act in.

A spec is one of:

- ``random``: uniform over the choices of each state (:func:`gspnr_cli.control.controllers.uniform`);
- ``first``: the first choice of each state (:func:`gspnr_cli.control.controllers.first`);
- a ``policy.npz`` written by ``gspnr solve``: refused when solved for another net; explored
  with the policy's own ``allow_wait`` so its states match (:func:`controllers.from_policy`);
- a handcrafted rules file (``.yaml``, ``.yml``, ``.toml``, kind ``policy-rules``): loaded with
  :func:`gspnr_cli.control.rules_file.load_rules` and turned into a controller by
  :func:`gspnr_cli.control.rules.controller_from_rules`.

Specs that need the same exploration (same ``allow_wait``) share one state space; a
policy.npz gets the MDP it was solved on (its own ``eta``), the others the default one.
Labels (the keys of ``simulate``'s summary.json and ``evaluate --json``, the rows of their tables)
are ``random``, ``first``, a policy.npz's file stem (``out/policy.npz``: ``policy``), or a rules
file's ``name:`` (its file stem when it has none), made unique with ``-2``, ``-3``... in the order
the specs are given.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping

from gspnr_cli.control.controllers import Controller, first, from_policy, uniform
from gspnr_cli.errors import GspnrError, ParameterError, literal
from gspnr_cli.planning.mdp import MDP, build_mdp
from gspnr_cli.model.net import Net
from gspnr_cli.planning.policy import Policy
from gspnr_cli.planning.reachability import DEFAULT_MAX_STATES, StateLimitError, StateSpace, explore

if TYPE_CHECKING:  # control.net_policy imports this module
    from gspnr_cli.control.net_policy import NetSubject

__all__ = ["Subject", "load_controllers", "load_subjects", "load_net_subjects", "spec_kind", "BUILTIN", "RULE_SUFFIXES", "ENGINES"]

BUILTIN = ("random", "first")
ENGINES = ("auto", "table", "net")
RULE_SUFFIXES = (".yaml", ".yml", ".toml")


@dataclass(eq=False)
class Subject:
    """One policy to simulate or evaluate, with the state space and MDP its controller acts in."""

    label: str
    spec: str
    kind: str  # 'random' | 'first' | 'policy' | 'rules'
    states: StateSpace
    mdp: MDP
    controller: Controller
    allow_wait: bool
    policy: Policy | None = None  # the solved policy (kind 'policy')
    rules: Any = None  # the RuleSet (kind 'rules')
    missing_mode: str = "random"  # how missing states were filled: random | first | error (callers refuse)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def missing_states(self) -> int:
        return int(self.controller.missing.sum())


def spec_kind(spec: str) -> str:
    """'random', 'first', 'policy' or 'rules' (a clear error for anything else)."""
    if spec in BUILTIN:
        return spec
    suffix = Path(spec).suffix.lower()
    if suffix == ".npz":
        return "policy"
    if suffix in RULE_SUFFIXES:
        from gspnr_cli.control.planner_file import is_planner_file

        return "planner" if is_planner_file(spec) else "rules"
    raise ParameterError("{} " + literal(f"{spec}: unknown policy type (use 'random', 'first', a policy.npz from "
                                         f"'gspnr solve', a rules file or a planner file .yaml/.yml/.toml)"), "policy")


def _base_name(spec: str, kind: str, obj: Any = None) -> str:
    """A spec's name before de-duplication: a rules file's ``name:``, else the file stem."""
    if kind in BUILTIN:
        return spec
    if kind in ("rules", "planner") and getattr(obj, "name", None):
        return str(obj.name)
    return Path(spec).stem or spec


def _labels(names: list[str]) -> list[str]:
    """``names`` made unique: the second ``a`` becomes ``a-2``, the third ``a-3`` (skipping a
    label already taken, e.g. an ``a-2`` given literally before)."""
    out: list[str] = []
    seen: dict[str, int] = {}
    for base in names:
        n = seen.get(base, 0) + 1
        seen[base] = n
        label = base if n == 1 else f"{base}-{n}"
        while label in out:  # 'a-2' given literally before
            n += 1
            label = f"{base}-{n}"
        out.append(label)
    return out


def _rules_api():
    try:
        from gspnr_cli.control.rules_file import load_rules
        from gspnr_cli.control.rules import controller_from_rules
    except ImportError as exc:  # pragma: no cover - only while the rules module is missing
        raise GspnrError(f"handcrafted rule files are not supported by this gspnr build ({exc})") from None
    return load_rules, controller_from_rules


def load_controllers(specs: list[str], net: Net, on_missing: str | None = None, *,
                     allow_wait: bool = False, max_states: int = DEFAULT_MAX_STATES,
                     progress: Callable[[int, int], None] | None = None,
                     planner_settings: Mapping[str, Any] | None = None) -> list[Subject]:
    """Resolve ``specs`` to controllers on ``net``.

    Each spec becomes a :class:`Subject`: its label, the state space and MDP it acts in, and
    its :class:`~gspnr_cli.control.controllers.Controller`, in the order of ``specs`` (the
    module docstring lists the specs and how labels are made unique). Specs that need the
    same exploration share one state space; a policy.npz gets the MDP it was solved on (its
    own ``eta``), the others the default one.

    Parameters
    ----------
    specs : list of str
        ``random``, ``first``, a ``policy.npz`` path, a rules file or a planner file
        (``.yaml``, ``.yml``, ``.toml``).
    net : Net
        The net the controllers act on.
    on_missing : str, optional
        Passed to :func:`gspnr_cli.control.rules.controller_from_rules`: how states a rules
        file does not decide are filled (``random``, ``first`` or ``error``; None: the file's
        ``fallback``).
    allow_wait : bool
        The exploration used for ``random``, ``first`` and rule files (a rule set that says
        ``allow_wait`` itself uses that); a policy.npz always uses its own.
    max_states : int
        Passed to :func:`~gspnr_cli.planning.reachability.explore`.
    progress : callable, optional
        Receives ``(markings, levels)`` during each exploration.
    planner_settings : mapping, optional
        Replace those keys of every planner file (:func:`gspnr_cli.control.planner_file.load_planner`).

    Returns
    -------
    list of Subject

    Raises
    ------
    ParameterError
        No spec, or a spec of unknown type.
    GspnrError
        A policy.npz solved for another net, an invalid rules or planner file (located), or a
        net :func:`~gspnr_cli.planning.reachability.explore` refuses.

    Example
    -------
    >>> from gspnr_cli import load_net
    >>> subjects = load_controllers(["random", "examples/navigation_rules.yaml", "random"],
    ...                             load_net("models/navigation.yaml"))
    >>> [(s.label, s.kind) for s in subjects]
    [('random', 'random'), ('nearest-first', 'rules'), ('random-2', 'random')]
    >>> subjects[0].states is subjects[1].states  # one exploration for all three
    True
    """
    if not specs:
        raise ParameterError("no policy given (use {} random, first, a policy.npz or a rules file)", "policy")
    kinds = [spec_kind(s) for s in specs]
    loaded: list[tuple[bool, Any]] = []  # (allow_wait, policy or rules)
    for spec, kind in zip(specs, kinds):
        if kind == "policy":
            from gspnr_cli.planning.policy_file import load

            pol = load(spec)
            pol.check_net(net, spec)
            loaded.append((bool(pol.params.get("allow_wait", False)), pol))
        elif kind == "rules":
            load_rules, _ = _rules_api()
            rules = load_rules(spec, net)
            loaded.append((bool(getattr(rules, "allow_wait", allow_wait)), rules))
        elif kind == "planner":
            from gspnr_cli.control.planner_file import load_planner

            spec_obj = load_planner(spec, net, planner_settings)
            loaded.append((spec_obj.allow_wait, spec_obj))
        else:
            loaded.append((allow_wait, None))
    labels = _labels([_base_name(spec, kind, obj) for spec, kind, (_, obj) in zip(specs, kinds, loaded)])
    spaces: dict[bool, StateSpace] = {}
    for wait in sorted({w for w, _ in loaded}):
        spaces[wait] = explore(net, allow_wait=wait, max_states=max_states, progress=progress)
    # a solved policy acts in the MDP it was solved on: same exploration, same eta
    mdps: dict[tuple[bool, float | None], MDP] = {}
    out: list[Subject] = []
    for spec, kind, label, (wait, obj) in zip(specs, kinds, labels, loaded):
        ss = spaces[wait]
        eta = float(obj.eta) if kind == "policy" else None
        if (wait, eta) not in mdps:
            mdps[(wait, eta)] = build_mdp(ss, eta=eta)
        mdp = mdps[(wait, eta)]
        if kind == "random":
            ctl = uniform(mdp, label)
        elif kind == "first":
            ctl = first(mdp, label)
        elif kind == "policy":
            ctl = from_policy(obj, ss, mdp, spec)
            ctl = replace(ctl, name=label)  # named after its file, not 'policy' (a timed one stays timed)
        mode = "random"
        if kind == "planner":  # its decision at every decision state (keyed by the marking: exact)
            from gspnr_cli.control.planner import Planner, planner_controller

            ctl = planner_controller(Planner(obj, net), ss, mdp, label)
        if kind == "rules":
            from gspnr_cli.control.rules import fallback_mode

            _, controller_from_rules = _rules_api()
            ctl = controller_from_rules(obj, ss, mdp, on_missing=on_missing)
            if ctl.name != label:
                ctl = Controller(label, ctl.prob, ctl.missing)
            mode = fallback_mode(obj, on_missing)
        out.append(Subject(label=label, spec=spec, kind=kind, states=ss, mdp=mdp, controller=ctl,
                           allow_wait=wait, policy=obj if kind == "policy" else None,
                           rules=obj if kind == "rules" else None, missing_mode=mode))
    return out


def load_subjects(specs: list[str], net: Net, on_missing: str | None = None, *, allow_wait: bool = False,
                  max_states: int = DEFAULT_MAX_STATES, engine: str = "table",
                  progress: Callable[[int, int], None] | None = None) -> list[Any]:
    """``specs`` resolved for ``engine`` (``simulate --engine``): ``table`` (every spec on the
    enumerated MDP: :func:`load_controllers`), ``net`` (the net-level engine, no state space:
    :func:`gspnr_cli.control.net_policy.load_net_subjects`) or ``auto``: planner files on the net,
    the others on the table engine unless the state space is past ``max_states`` (then on the net,
    a policy.npz still needs its state space). Subjects keep the order of ``specs``."""
    if engine not in ENGINES:
        raise ParameterError("{} " + literal(f"{engine}: unknown engine (use {', '.join(ENGINES)})"), "engine")
    if engine == "table":
        return load_controllers(specs, net, on_missing, allow_wait=allow_wait, max_states=max_states,
                                progress=progress)
    if engine == "net":
        return load_net_subjects(specs, net, on_missing, allow_wait=allow_wait)
    kinds = [spec_kind(s) for s in specs]
    on_net = [k == "planner" for k in kinds]
    table_specs = [s for s, n in zip(specs, on_net) if not n]
    table: list[Any] = []
    if table_specs:
        try:
            table = load_controllers(table_specs, net, on_missing, allow_wait=allow_wait, max_states=max_states,
                                     progress=progress)
        except GspnrError as exc:
            if not isinstance(exc, StateLimitError) or "policy" in [spec_kind(s) for s in table_specs]:
                raise
            on_net = [True] * len(specs)
            table = []
    nets = load_net_subjects([s for s, n in zip(specs, on_net) if n], net, on_missing,
                             allow_wait=allow_wait) if any(on_net) else []
    out, ti, ni = [], iter(table), iter(nets)
    for n in on_net:
        out.append(next(ni) if n else next(ti))
    for o, lab in zip(out, _labels([o.label for o in out])):  # unique across the two groups too
        o.label = lab
    return out


def load_net_subjects(specs: list[str], net: Net, on_missing: str | None = None, *,
                      allow_wait: bool = False, planner_settings: Mapping[str, Any] | None = None) -> list[NetSubject]:
    """``--policy`` specs resolved for the net-level engine: ``random``, ``first``, rules files and
    planner files (a ``policy.npz`` needs its state space: an error). Labels as
    :mod:`gspnr_cli.control.specs` gives them."""
    from gspnr_cli.control.net_policy import NetSubject

    if not specs:
        raise ParameterError("no policy given (use {} random, first, a rules file or a planner file)", "policy")
    kinds = [spec_kind(s) for s in specs]
    objs: list[Any] = []
    for spec, kind in zip(specs, kinds):
        if kind == "policy":
            raise ParameterError("{} " + literal(f"{spec}: a solved policy needs the state space; the net-level "
                                                 f"engine runs random, first, rules files and planner files ")
                                 + "(use {} table)", "policy", "engine")
        if kind == "rules":
            from gspnr_cli.control.rules_file import load_rules
            objs.append(load_rules(spec, net))
        elif kind == "planner":
            from gspnr_cli.control.planner_file import load_planner
            objs.append(load_planner(spec, net, planner_settings))
        else:
            objs.append(None)
    labels = _labels([_base_name(s, k, o) for s, k, o in zip(specs, kinds, objs)])
    out = []
    for spec, kind, label, obj in zip(specs, kinds, labels, objs):
        wait = bool(getattr(obj, "allow_wait", allow_wait)) if obj is not None else allow_wait
        mode = "random"
        if kind == "rules":
            from gspnr_cli.control.rules import fallback_mode
            mode = fallback_mode(obj, on_missing)
        out.append(NetSubject(label=label, spec=spec, kind=kind, allow_wait=wait,
                              rules=obj if kind == "rules" else None,
                              planner=obj if kind == "planner" else None, missing_mode=mode))
    return out
