"""GreatSPN's text format (``.net`` + ``.def``), the input of its command-line solvers: writer
and reader.

The layout (as GreatSPN's editor writes and reads it; docs/interop.md lists the sources):

``.net``::

    |0|
    |                               (comment lines may stand between |0| and |)
    f NMP NP NRP NT NG 0 0          counts: marking parameters, places, rate parameters,
                                    transitions, priority groups (then two zeros: colour sets, layers)
    NAME VALUE X Y 0                one line per marking parameter (integer constants)
    NAME MARKING X Y TX TY 0        one line per place; MARKING < 0: the value of marking parameter -MARKING
    NAME VALUE X Y 0                one line per rate parameter (real constants)
    NAME X Y PRIORITY               one line per priority group (G1, G2, ...)
    NAME DELAY ENAB GROUP NIN ORIENT X Y TX TY RX RY 0    one line per transition, then its arcs:
       MULT PLACE NPOINTS 0         NIN input arcs (PLACE: 1-based index), each followed by
                                    NPOINTS lines "X Y" (the arc's bends)
       NOUT                         then the output arcs
       ...
       NINH                         then the inhibitor arcs
       ...

Transitions: ``GROUP`` 0 is timed (exponential; ``DELAY`` its rate, ``ENAB`` 0 infinite
servers, ``k`` > 0 k servers); ``GROUP`` g > 0 and ``ENAB`` 1 is immediate with the priority of
group g and ``DELAY`` its weight (0: an ``action``, the GSPNR toolbox's convention as in
PNPRO). A ``DELAY`` < 0 is the value of rate parameter ``-DELAY`` (``-510``: a
marking-dependent rate defined in the ``.def`` file, not supported). Names are single tokens
(no blanks; ``|`` starts GreatSPN's superposition tags) and are kept verbatim (GreatSPN's
editor renames ``-`` and ``'`` when it imports a ``.net``).

``.def``: marking-dependent definitions (``|k`` lines), then ``|256``, ``%``, ``|`` and the
colour/measure definitions. The writer writes the minimal file GreatSPN's editor writes for
a plain GSPN (``|256``, ``%``, ``|``); the reader refuses marking-dependent and colour
definitions.

The writer orders transitions as GreatSPN's tools expect (timed first, then immediate by
increasing priority; by name within each) and coordinates are the editor's divided by 6 (the
editor's convention). Rewards, resources and robot classes go to the rewards sidecar.

Not supported on import (one located line, exit 2): coloured places/arcs/guards,
deterministic or general transitions, load- or marking-dependent rates, unknown marking or
rate parameter indices, arcs to unknown places, duplicate names.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Mapping

from gspnr_cli.errors import GspnrError, ParameterError, literal
from gspnr_cli.io.pnpro_writer import layout, number
from gspnr_cli.model.net import ACTION, INFINITE, RANDOM, TIMED, ArcDef, Net, TransitionDef, build_net

__all__ = ["net_text", "def_text", "check_net_format", "import_greatspn", "def_path", "net_path",
           "is_greatspn_path", "looks_like_net"]

SCALE = 6.0  # editor units per .net unit
_NAME_OK = re.compile(r"^[^\s|]+$")
MARKING_DEPENDENT = -510.0


def _coord(v: float) -> str:
    return f"{float(v) / SCALE:.6f}"


def check_net_format(net: Net) -> None:
    """What the .net format cannot hold: one line naming the element."""
    for what, names in (("place", net.places), ("transition", net.transitions)):
        for n in names:
            if not _NAME_OK.match(n):
                why = "'|' (GreatSPN's tag separator)" if "|" in n else "a blank"
                raise GspnrError(f"{what} '{n}': its name has {why}, which a GreatSPN .net file cannot hold "
                                 f"(names are single words)")
            if n == "|" or n.startswith("|"):
                raise GspnrError(f"{what} '{n}': a GreatSPN .net name cannot start with '|'")


def net_text(net: Net, positions: dict[str, tuple[float, float]] | None = None) -> str:
    """The ``.net`` file of ``net`` (module doc)."""
    check_net_format(net)
    pos = positions if positions is not None else layout(net)
    kind, rate, weight = net.kind.tolist(), net.rate.tolist(), net.weight.tolist()
    servers, priority = net.servers.tolist(), net.priority.tolist()
    groups = sorted({priority[j] for j in range(net.n_transitions) if kind[j] != TIMED})
    group_of = {p: i + 1 for i, p in enumerate(groups)}
    order = sorted(range(net.n_transitions), key=lambda j: (0 if kind[j] == TIMED else priority[j], j))
    out = ["|0|", "|", f"f 0 {net.n_places} 0 {net.n_transitions} {len(groups)} 0 0"]
    initial = net.initial.tolist()
    for i, p in enumerate(net.places):
        x, y = pos[p]
        out.append(f"{p} {int(initial[i])} {_coord(x)} {_coord(y)} {_coord(x + 1.5)} {_coord(y - 1.5)} 0")
    for g in groups:
        out.append(f"G{group_of[g]} 0.0 0.0 {g}")
    pre, post, inh = net.pre.tocsr(), net.post.tocsr(), net.inhibit.tocsr()

    def arcs(m, j: int) -> list[str]:
        lo, hi = m.indptr[j], m.indptr[j + 1]
        return [f"   {int(w)} {int(p) + 1} 0 0" for p, w in zip(m.indices[lo:hi].tolist(), m.data[lo:hi].tolist())]

    for j in order:
        t = net.transitions[j]
        x, y = pos[t]
        if kind[j] == TIMED:
            delay, enab, group = number(rate[j]), 0 if servers[j] == INFINITE else int(servers[j]), 0
        else:
            delay = "0.0" if kind[j] == ACTION else number(weight[j])
            enab, group = 1, group_of[priority[j]]
            assert kind[j] in (ACTION, RANDOM)
        ins, outs, inhs = arcs(pre, j), arcs(post, j), arcs(inh, j)
        out.append(f"{t} {delay} {enab} {group} {len(ins)} 0 {_coord(x)} {_coord(y)} {_coord(x + 1.0)} "
                   f"{_coord(y - 1.5)} {_coord(x + 1.0)} {_coord(y + 1.5)} 0")
        out.extend(ins)
        out.append(f"   {len(outs)}")
        out.extend(outs)
        out.append(f"   {len(inhs)}")
        out.extend(inhs)
    return "\n".join(out) + "\n"


def def_text(net: Net) -> str:
    """The ``.def`` file: no marking-dependent or colour definitions."""
    return "|256\n%\n|\n"


def def_path(path: str) -> str:
    p = Path(path)
    return str(p.with_suffix(".def"))


def net_path(path: str) -> str:
    p = Path(path)
    return str(p.with_suffix(".net"))


def is_greatspn_path(path: str) -> bool:
    return Path(path).suffix.lower() in (".net", ".def")


def looks_like_net(path: str) -> bool:
    """Whether a file starts like a GreatSPN .net file (``|0|``)."""
    try:
        with open(path, "rb") as f:
            return f.read(16).lstrip().startswith(b"|0|")
    except OSError:
        return False


# --- reading ------------------------------------------------------------------------------------

class _Lines:
    def __init__(self, name: str, text: str):
        self.name = name
        self.lines = text.splitlines()
        self.i = 0

    def error(self, message: str, line: int | None = None) -> GspnrError:
        return GspnrError(message, self.name, line if line is not None else self.i, None)

    def next(self, what: str) -> tuple[int, list[str]]:
        while self.i < len(self.lines):
            self.i += 1
            raw = self.lines[self.i - 1]
            if raw.strip():
                return self.i, raw.split()
        raise self.error(f"unexpected end of file: expected {what}", len(self.lines))


def _int(lines: _Lines, tok: str, what: str, line: int) -> int:
    try:
        return int(tok)
    except ValueError:
        raise lines.error(f"{what}: expected an integer (got '{tok}')", line) from None


def _float(lines: _Lines, tok: str, what: str, line: int) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise lines.error(f"{what}: expected a number (got '{tok}')", line) from None
    if not math.isfinite(v):
        raise lines.error(f"{what}: not a finite number ('{tok}')", line)
    return v


_TEMPLATE_VALUE = -7134  # GreatSPN's value of a template parameter (no value of its own)


def _parameter(lines: _Lines, given: Mapping[str, str | float], used: set[str], kind: str,
               placeholder: str) -> tuple[str, float, str, int]:
    """The next ``kind`` (marking, rate) parameter line: its name, its value (``given`` overrides
    the file's; the name is then added to ``used``), that value's text and the line number. A
    template without a value is refused, naming the ``const`` that would give it one."""
    ln, parts = lines.next(f"a {kind} parameter")
    pname = parts[0]
    value = parts[1] if len(parts) > 1 else ""
    if pname in given:
        value = str(given[pname])
        used.add(pname)
    v = _float(lines, value, f"{kind} parameter '{pname}'", ln)
    if v == _TEMPLATE_VALUE:
        raise ParameterError(literal(f"{kind} parameter '{pname}' is a template without a value: give one with ")
                             + "{} " + literal(f"{pname}={placeholder}"), "const", file=lines.name, line=ln)
    return pname, v, value, ln


def _skip_layers(lines: _Lines, parts: list[str], k: int, line: int, what: str) -> list[str]:
    """Skip the layer list (numbers ending with 0) from ``parts[k]``; the rest of the line."""
    while True:
        if k >= len(parts):
            raise lines.error(f"{what}: the line ends before its layer list (a list of numbers ending with 0)", line)
        v = _int(lines, parts[k], f"{what}: layer", line)
        k += 1
        if v == 0:
            return parts[k:]


def import_greatspn(path: str, constants: Mapping[str, str | float] | None = None) -> Net:
    """A GreatSPN ``.net`` (+ ``.def`` beside it, if present) as a :class:`Net`.

    ``path`` may name either file. ``constants`` override marking and rate parameters by name.
    Places named ``r.*`` are resources, others robot places of class ``robot`` (as PNPRO).
    """
    from gspnr_cli.io.source import read_text

    npath = net_path(path) if Path(path).suffix.lower() == ".def" else path
    name, text = read_text(npath)
    dpath = def_path(npath) if Path(npath).suffix.lower() == ".net" else None
    def_name, def_src = None, None
    if dpath and Path(dpath).is_file():
        def_name, def_src = read_text(dpath)
    marking_dependent = _read_def(def_name, def_src) if def_src is not None else {}
    return _parse_net(name, text, constants or {}, marking_dependent, Path(npath).stem,
                      [(name, text)] + ([(def_name, def_src)] if def_src is not None else []))


def _read_def(name: str, text: str) -> dict[int, int]:
    """Transition index -> line of its marking-dependent definition; colour definitions refused."""
    out: dict[int, int] = {}
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        s = lines[i].strip()
        i += 1
        if s == "|256":
            break
        if s.startswith("|"):
            try:
                out[int(s[1:])] = i
            except ValueError:
                raise GspnrError(f"cannot read the definition header '{s}' (expected |N or |256)", name, i) from None
    # after |256: '%', then '|', then colour/measure definitions '(name type x y (@...'
    seen_bar = False
    while i < len(lines):
        s = lines[i].strip()
        i += 1
        if s == "|":
            seen_bar = True
            continue
        if seen_bar and s.startswith("("):
            raise GspnrError(f"colour or measure definition '{s.split()[0][1:]}' is not supported (coloured nets "
                             f"and .def measures are not imported)", name, i)
    return out


def _parse_net(name: str, text: str, constants: Mapping[str, str | float], mdep: dict[int, int], stem: str,
               sources: list[tuple[str, str]]) -> Net:
    import hashlib

    from gspnr_cli import __version__
    from gspnr_cli.io.xml import place_def

    L = _Lines(name, text)
    ln, parts = L.next("the '|0|' header")
    if parts[0] != "|0|":
        raise L.error(f"not a GreatSPN .net file: expected '|0|' on the first line (got '{parts[0]}')", ln)
    while True:
        ln, parts = L.next("the '|' line that ends the comment")
        if parts[0].startswith("|"):
            break
    ln, parts = L.next("the 'f' line of counts")
    if parts[0] != "f" or len(parts) < 7:
        raise L.error("expected the counts line 'f NMP NP NRP NT NG 0 [0]'", ln)
    nmp, np_, nrp, nt, ng = (_int(L, parts[k + 1], f"count #{k + 1}", ln) for k in range(5))
    if _int(L, parts[6], "colour set count", ln) != 0:
        raise L.error("colour sets are not supported (coloured GreatSPN net)", ln)
    if min(nmp, np_, nrp, nt, ng) < 0:
        raise L.error("negative counts", ln)
    given = dict(constants)
    used: set[str] = set()

    mpars: list[tuple[str, int]] = []
    for _ in range(nmp):
        pname, v, value, ln = _parameter(L, given, used, "marking", "N")
        if v != int(v) or v < 0:
            raise L.error(f"marking parameter '{pname}': must be an integer >= 0 (got {value})", ln)
        mpars.append((pname, int(v)))

    places = []
    names: dict[str, tuple[str, int]] = {}
    for _ in range(np_):
        ln, parts = L.next("a place")
        if len(parts) < 6:
            raise L.error("a place line needs: NAME MARKING X Y TAGX TAGY 0", ln)
        pname = parts[0]
        if "|" in pname:
            raise L.error(f"place '{pname}': superposition tags ('|') are not supported", ln)
        if pname in names:
            raise L.error(f"place '{pname}': the name is already used by a {names[pname][0]} (line {names[pname][1]})", ln)
        m = _int(L, parts[1], f"place '{pname}': marking", ln)
        if m < 0:
            k = -m
            if m <= -10000:
                raise L.error(f"place '{pname}': coloured initial marking is not supported", ln)
            if k > len(mpars):
                raise L.error(f"place '{pname}': marking -{k} names marking parameter #{k}, but the file has "
                              f"{len(mpars)}", ln)
            m = mpars[k - 1][1]
        for t in parts[2:6]:
            _float(L, t, f"place '{pname}': position", ln)
        rest = _skip_layers(L, parts, 6, ln, f"place '{pname}'")
        if rest:
            raise L.error(f"place '{pname}': coloured places (colour domain '{' '.join(rest[2:]) or ' '.join(rest)}') "
                          f"are not supported", ln)
        names[pname] = ("place", ln)
        places.append(place_def(pname, m))

    rpars: list[tuple[str, float]] = [_parameter(L, given, used, "rate", "X")[:2] for _ in range(nrp)]

    prio_of_group: list[int] = []
    for _ in range(ng):
        ln, parts = L.next("a priority group")
        if len(parts) < 4:
            raise L.error("a priority group line needs: NAME X Y PRIORITY", ln)
        p = _int(L, parts[3], f"group '{parts[0]}': priority", ln)
        if p < 1:
            raise L.error(f"group '{parts[0]}': priority must be >= 1 (got {p})", ln)
        prio_of_group.append(p)

    unknown = sorted(set(given) - used)
    if unknown:
        known = ", ".join([n for n, _ in mpars] + [n for n, _ in rpars]) or "none"
        raise ParameterError("{} " + literal(f"{unknown[0]}: the file declares no parameter '{unknown[0]}' "
                                             f"(declared: {known})"), "const", file=name)

    transitions: list[TransitionDef] = []
    arcs: list[ArcDef] = []
    for ti in range(nt):
        ln, parts = L.next("a transition")
        if len(parts) < 13:
            raise L.error("a transition line needs: NAME DELAY ENAB GROUP NIN ORIENT X Y TX TY RX RY 0", ln)
        tname = parts[0]
        label = f"transition '{tname}'"
        if "|" in tname:
            raise L.error(f"{label}: superposition tags ('|') are not supported", ln)
        if tname in names:
            raise L.error(f"{label}: the name is already used by a {names[tname][0]} (line {names[tname][1]})", ln)
        names[tname] = ("transition", ln)
        if parts[1] == "*":
            raise L.error(f"{label}: a delay given as an expression ('*') is not supported", ln)
        delay = _float(L, parts[1], f"{label}: delay", ln)
        enab = _int(L, parts[2], f"{label}: servers/enabling", ln)
        group = _int(L, parts[3], f"{label}: group", ln)
        nin = _int(L, parts[4], f"{label}: number of input arcs", ln)
        for t in parts[6:12]:
            _float(L, t, f"{label}: position", ln)
        rest = _skip_layers(L, parts, 12, ln, label)
        if rest:
            raise L.error(f"{label}: guards (coloured nets) are not supported", ln)
        if delay == MARKING_DEPENDENT:
            where = f" (.def line {mdep[ti + 1]})" if (ti + 1) in mdep else ""
            raise L.error(f"{label}: a marking-dependent delay{where} is not supported", ln)
        if delay < 0:
            k = int(-delay)
            if k != -delay or k > len(rpars):
                raise L.error(f"{label}: delay {parts[1]} names rate parameter #{-delay:g}, but the file has "
                              f"{len(rpars)}", ln)
            delay = rpars[k - 1][1]
        if group == 0:
            if enab < 0:
                raise L.error(f"{label}: load-dependent rates (servers {enab}) are not supported", ln)
            if delay <= 0:
                raise L.error(f"{label}: the rate must be > 0 (got {delay:g})", ln)
            transitions.append(TransitionDef(tname, "timed", rate=delay, servers=INFINITE if enab == 0 else enab))
        elif group == 127:
            raise L.error(f"{label}: deterministic or general transitions (group 127) are not supported", ln)
        elif enab == 1 and 1 <= group <= len(prio_of_group):
            prio = prio_of_group[group - 1]
            if delay < 0:
                raise L.error(f"{label}: the weight must be >= 0 (got {delay:g})", ln)
            if delay == 0:  # the GSPNR toolbox's controllable transition
                transitions.append(TransitionDef(tname, "action", priority=prio))
            else:
                transitions.append(TransitionDef(tname, "random", weight=delay, priority=prio))
        elif group > len(prio_of_group):
            raise L.error(f"{label}: priority group {group} does not exist (the file has {len(prio_of_group)})", ln)
        else:
            raise L.error(f"{label}: unrecognised transition type (servers {enab}, group {group})", ln)
        count = nin
        seen: set[tuple[int, str]] = set()
        for direction in ("in", "out", "inhibitor"):
            if direction != "in":
                aln, aparts = L.next(f"the number of {direction} arcs of {label}")
                count = _int(L, aparts[0], f"{label}: number of {direction} arcs", aln)
            if count < 0:
                raise L.error(f"{label}: negative number of {direction} arcs", L.i)
            for _ in range(count):
                aln, aparts = L.next(f"an arc of {label}")
                if len(aparts) < 4:
                    raise L.error(f"{label}: an arc line needs: MULT PLACE NPOINTS 0", aln)
                mult = _int(L, aparts[0], f"{label}: arc multiplicity", aln)
                pidx = _int(L, aparts[1], f"{label}: arc place", aln)
                npts = _int(L, aparts[2], f"{label}: arc points", aln)
                arest = _skip_layers(L, aparts, 3, aln, f"{label}: arc")
                if arest:
                    raise L.error(f"{label}: coloured or marking-dependent arc expressions are not supported", aln)
                if not 1 <= pidx <= len(places):
                    raise L.error(f"{label}: arc to unknown place #{pidx} (the file has {len(places)} places)", aln)
                w = abs(mult)  # a negative multiplicity is a 'broken' (drawn-apart) arc
                if w == 0:
                    raise L.error(f"{label}: arc multiplicity 0", aln)
                if w >= 20000:
                    raise L.error(f"{label}: arc multiplicities given by parameters are not supported", aln)
                pname = places[pidx - 1].name
                if (pidx, direction) in seen:
                    raise L.error(f"{label}: two {direction} arcs with place '{pname}'", aln)
                seen.add((pidx, direction))
                for _ in range(max(npts, 0)):
                    pln, pparts = L.next(f"a point of an arc of {label}")
                    if len(pparts) != 2:
                        raise L.error(f"{label}: expected an arc point 'X Y'", pln)
                arcs.append(ArcDef(pname, tname, direction, w))
    for i in range(L.i, len(L.lines)):
        if L.lines[i].strip():
            raise L.error(f"unexpected content after the last transition: '{L.lines[i].strip()[:40]}'", i + 1)
    provenance = {"tool": f"gspnr {__version__}",
                  "sources": [{"path": n, "sha256": hashlib.sha256(t.encode('utf-8')).hexdigest()} for n, t in sources],
                  "imported": {"format": "GreatSPN net/def",
                               "constants": {**{n: v for n, v in mpars}, **{n: v for n, v in rpars}}}}
    return build_net(places, transitions, arcs, name=stem, provenance=provenance)
