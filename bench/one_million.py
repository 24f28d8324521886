"""The issue's end-to-end target: a ~1,000,000-marking model explored and solved (discounted,
gamma 0.99, epsilon 1e-6) in under 30 s within 2 GiB. Run under `/usr/bin/time -v` for peak RSS:

    /usr/bin/time -v .venv/bin/python bench/one_million.py 15 4
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from stress_family import stress_net  # noqa: E402

from gspnr_cli.planning.planner import solve  # noqa: E402


def main() -> None:
    n, r = (int(sys.argv[1]), int(sys.argv[2])) if len(sys.argv) == 3 else (15, 4)
    net = stress_net(n, r)
    t = time.perf_counter()
    res = solve(net)
    total = time.perf_counter() - t
    s = res.summary
    print(json.dumps({"n": n, "r": r, "markings": s["markings"], "choices": s["choices"],
                      "nonzeros": s["nonzeros"], "seconds": s["seconds"], "total": round(total, 2),
                      "iterations": s["iterations"], "bound": s["bound"]}))


if __name__ == "__main__":
    main()
