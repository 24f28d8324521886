"""A flexible-manufacturing-cell family for benchmarks, unlike the map-shaped ones: places hold
many tokens (parts and machines), machines are shared resources, and decisions pick machines.

``fms_net(n)`` has ``n`` parts of each of three types in a closed loop, as in Ciardo's FMS. A
part of type ``i`` is machined on its own machines ``Mi`` (2, 2 and 1 of them, ``servers``
as many) or, by choice, on the shared flexible machine ``F`` (1, slower); a finished type-1 and
type-2 part are assembled on the station ``S`` into a product worth 10 and both go back to the
start; a finished type-3 part ships alone (worth 4) and goes back. Holding costs of -0.1 per
finished part waiting (place rewards per token, on three places) make the planner balance
the machines. Markings grow roughly like n^5 (see ``make bench``).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from gspnr_cli.io import load_net
from gspnr_cli.model.net import Net

OWN = {1: (2, 0.3), 2: (2, 0.25), 3: (1, 0.4)}  # type -> (own machines, rate per machine)
FLEX_RATE = 0.15


def fms_text(n: int) -> str:
    """The hand-written net (``kind: net``) of the family's member ``n``."""
    places = [("F", 1), ("S", 1)]
    transitions: list[tuple[str, str, float | None, int | None]] = []
    arcs = []
    for i, (machines, rate) in OWN.items():
        places += [(f"P{i}", n), (f"M{i}", machines), (f"P{i}onM{i}", 0), (f"P{i}onF", 0), (f"P{i}done", 0)]
        transitions += [(f"Start{i}M", "action", None, None), (f"Start{i}F", "action", None, None),
                        (f"End{i}M", "timed", rate, machines), (f"End{i}F", "timed", FLEX_RATE, 1)]
        arcs += [(f"P{i}", f"Start{i}M"), (f"M{i}", f"Start{i}M"), (f"Start{i}M", f"P{i}onM{i}"),
                 (f"P{i}onM{i}", f"End{i}M"), (f"End{i}M", f"P{i}done"), (f"End{i}M", f"M{i}"),
                 (f"P{i}", f"Start{i}F"), ("F", f"Start{i}F"), (f"Start{i}F", f"P{i}onF"),
                 (f"P{i}onF", f"End{i}F"), (f"End{i}F", f"P{i}done"), (f"End{i}F", "F")]
    places.append(("Assembling", 0))
    transitions += [("Assemble", "action", None, None), ("EndAssembly", "timed", 0.2, 1),
                    ("Ship3", "timed", 0.5, 1)]
    arcs += [("P1done", "Assemble"), ("P2done", "Assemble"), ("S", "Assemble"), ("Assemble", "Assembling"),
             ("Assembling", "EndAssembly"), ("EndAssembly", "S"), ("EndAssembly", "P1"), ("EndAssembly", "P2"),
             ("P3done", "Ship3"), ("Ship3", "P3")]
    lines = [f"kind: net\nname: fms_n{n}\nplaces:"]
    lines += [f"  - {{name: {p}, tokens: {k}}}" for p, k in places]
    lines.append("transitions:")
    for name, kind, rate, servers in transitions:
        extra = f", rate: {rate}, servers: {servers}" if kind == "timed" else ""
        lines.append(f"  - {{name: {name}, kind: {kind}{extra}}}")
    lines.append("arcs:")
    lines += [f"  - {{from: {a}, to: {b}}}" for a, b in arcs]
    lines += ["rewards:", "  - {transition: EndAssembly, value: 10}", "  - {transition: Ship3, value: 4}"]
    lines += [f"  - {{place: P{i}done, value: -0.1, per_token: true}}" for i in OWN]
    return "\n".join(lines) + "\n"


def fms_net(n: int) -> Net:
    """The family's member ``n`` as a :class:`Net`."""
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"fms_{n}.yaml"
        path.write_text(fms_text(n))
        return load_net(str(path))
