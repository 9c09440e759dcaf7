"""Tables from `stereo2view eval disparity --json` output: dense bad-2 / EPE over all GT pixels
per dataset and backend, and |Δ bad-2| of the shift and range protocols.

    python scripts/summarise_eval.py docs/results/eval_learned_v1.json
"""

from __future__ import annotations

import json
import sys


def main(path: str) -> None:
    res = json.load(open(path))
    backends = res["config"]["backends"]
    protos = res["config"]["protocols"]
    print("| data | " + " | ".join(f"{b} bad-2 / EPE" for b in backends) + " |")
    print("|---|" + "---|" * len(backends))
    for dname, d in res["datasets"].items():
        cells = []
        for b in backends:
            m = d["mean"][b]["plain"]["dense"]["all"]
            key = "d1" if dname == "kitti2015" else "bad2"
            cells.append(f"{m[key]:.2f} % / {m['epe']:.2f}" + (" (D1)" if key == "d1" else ""))
        print(f"| {dname} | " + " | ".join(cells) + " |")
    for p in protos:
        if p == "plain":
            continue
        print(f"\n|Δ bad-2| dense, {p} vs plain:")
        for dname, d in res["datasets"].items():
            vals = []
            for b in backends:
                rec = d["mean"][b][p].get("delta_bad2", {})
                v = rec.get("dense_all", float("nan"))
                vals.append(f"{b} {v:.2f} pp")
            print(f"  {dname}: " + ", ".join(vals))


if __name__ == "__main__":
    main(sys.argv[1])
