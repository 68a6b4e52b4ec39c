"""Compare two bench runs episode by episode (e.g. a recorded run and its replay).

    .venv/bin/python benchmarks/replay_check.py runs/bench runs/bench-replay [--json out.json]

Prints how many episodes match exactly on every measured figure that does not depend on
the machine (success, steady-state errors, alignment error, depth, violations, estimate
error, phase times), and the differences where they do not.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from qpservo.run.report import REPRODUCIBLE_FIELDS

FIELDS = (*REPRODUCIBLE_FIELDS, "ticks")


def load(folder: str) -> dict[str, dict]:
    rows = json.loads((Path(folder) / "episodes.json").read_text(encoding="utf-8"))
    return {Path(r["job"]["out_dir"]).name: r["report"] for r in rows}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    a, b = load(args.a), load(args.b)
    common = sorted(set(a) & set(b))
    diffs = {}
    for name in common:
        d = {
            k: (a[name].get(k), b[name].get(k)) for k in FIELDS if a[name].get(k) != b[name].get(k)
        }
        pa = [p.get("end_s") for p in a[name].get("phases") or []]
        pb = [p.get("end_s") for p in b[name].get("phases") or []]
        if pa != pb:
            d["phase_end_s"] = (pa, pb)
        if d:
            diffs[name] = d
    print(
        f"episodes in both: {len(common)} (only in {args.a}: {len(set(a) - set(b))}, "
        f"only in {args.b}: {len(set(b) - set(a))})"
    )
    print(f"identical on {', '.join(FIELDS)} and phase times: {len(common) - len(diffs)}")
    for name, d in diffs.items():
        print(f"  {name}: " + "; ".join(f"{k}: {x} != {y}" for k, (x, y) in d.items()))
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                {"common": len(common), "identical": len(common) - len(diffs), "diffs": diffs},
                indent=2,
            )
            + "\n",
            encoding="utf-8",
        )
    return 0 if not diffs and common else 1


if __name__ == "__main__":
    sys.exit(main())
