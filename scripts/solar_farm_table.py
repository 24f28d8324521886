"""Print the solar-farm comparison table of ``make reproduce`` (Markdown) from its outputs.

Reads ``DIR/sim/summary.json`` (``gspnr simulate``: 200 runs of 3600 time units, inspections
tracked) and, when present, ``DIR/evaluate.json`` (``gspnr evaluate --objective average``:
the exact long-run reward and inspections per unit of time of each policy). Time units are seconds, so the
tracked firings of a run are the panels inspected in one hour.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

NAMES = {"random": "random", "handcrafted": "handcrafted (greedy)", "mopn": "MOPN (--untimed)",
         "gspnr_discounted": "GSPNR discounted (gamma 0.99)", "gspnr_average": "GSPNR average"}


def ci(c: dict, scale: float = 1.0) -> str:
    lo, hi = c["ci95"]
    return f"{c['mean'] * scale:.3f} ± {(hi - lo) / 2 * scale:.3f}"


def main(out: Path) -> None:
    s = json.loads((out / "sim" / "summary.json").read_text())
    exact, exact_insp = {}, {}
    ev = out / "evaluate.json"
    if ev.exists():
        for label, e in json.loads(ev.read_text())["policies"].items():
            exact[label] = e["value"]
            tracked = s["policies"][label]["tracked"]["transitions"] if label in s["policies"] else []
            exact_insp[label] = sum(e["throughput"][t] for t in tracked)
    hour = 3600.0
    print(f"{s['runs']} runs x {s['horizon']:g} time units per policy, seed {s['seed']}; mean ± 95% CI half-width "
          f"({s['policies'][s['policy_order'][0]]['ci']})\n")
    print("| policy | panels inspected per hour | reward per unit of time | exact long run: panels per hour | "
          "exact long run: reward per unit of time |")
    print("|" + "---|" * 5)
    for label in s["policy_order"]:
        p = s["policies"][label]
        ex = f"{exact[label]:.4f}" if label in exact else "-"
        ei = f"{exact_insp[label] * hour:.2f}" if label in exact_insp else "-"
        print(f"| {NAMES.get(label, label)} | {ci(p['tracked']['per_time'], hour)} | {ci(p['reward']['per_time'])} "
              f"| {ei} | {ex} |")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "out/solar_farm"))
