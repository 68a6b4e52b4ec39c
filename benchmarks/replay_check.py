"""Compare two bench runs episode by episode (e.g. a recorded run and its replay).

    .venv/bin/python benchmarks/replay_check.py runs/bench runs/bench-replay [--json out.json]

Prints how many episodes match exactly on every measured figure that does not depend on
the machine (success, steady-state errors, alignment error, depth, violations, estimate
error, phase times), and the differences where they do not. With ``--rtol R`` numbers that
agree to a relative R count as equal (for runs of code whose floating-point arithmetic was
reordered), and the largest relative difference is printed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from qpservo.run.report import REPRODUCIBLE_FIELDS

FIELDS = (*REPRODUCIBLE_FIELDS, "ticks")


def rel_diff(x, y) -> float:
    """Largest relative difference between two JSON values (inf where they differ in kind)."""
    if isinstance(x, dict) and isinstance(y, dict):
        if x.keys() != y.keys():
            return float("inf")
        return max((rel_diff(x[k], y[k]) for k in x), default=0.0)
    if isinstance(x, list) and isinstance(y, list):
        if len(x) != len(y):
            return float("inf")
        return max((rel_diff(a, b) for a, b in zip(x, y, strict=True)), default=0.0)
    if isinstance(x, bool) or isinstance(y, bool) or x is None or y is None:
        return 0.0 if x == y else float("inf")
    if isinstance(x, int | float) and isinstance(y, int | float):
        if x == y:
            return 0.0
        return abs(x - y) / max(abs(x), abs(y))
    return 0.0 if x == y else float("inf")


def load(folder: str) -> dict[str, dict]:
    rows = json.loads((Path(folder) / "episodes.json").read_text(encoding="utf-8"))
    return {Path(r["job"]["out_dir"]).name: r["report"] for r in rows}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--json", default=None)
    ap.add_argument("--rtol", type=float, default=0.0, help="relative tolerance (default exact)")
    args = ap.parse_args()
    a, b = load(args.a), load(args.b)
    common = sorted(set(a) & set(b))
    diffs = {}
    worst = 0.0
    for name in common:
        pairs = {k: (a[name].get(k), b[name].get(k)) for k in FIELDS}
        pa = [p.get("end_s") for p in a[name].get("phases") or []]
        pb = [p.get("end_s") for p in b[name].get("phases") or []]
        pairs["phase_end_s"] = (pa, pb)
        r = {k: rel_diff(x, y) for k, (x, y) in pairs.items()}
        worst = max([worst, *(v for v in r.values() if v != float("inf"))])
        d = {k: pairs[k] for k, v in r.items() if v > args.rtol}
        if d:
            diffs[name] = d
    print(
        f"episodes in both: {len(common)} (only in {args.a}: {len(set(a) - set(b))}, "
        f"only in {args.b}: {len(set(b) - set(a))})"
    )
    same = "identical" if args.rtol == 0 else f"equal within rtol {args.rtol:g}"
    print(f"{same} on {', '.join(FIELDS)} and phase times: {len(common) - len(diffs)}")
    print(f"largest relative difference of a number: {worst:.2e}")
    for name, d in diffs.items():
        print(f"  {name}: " + "; ".join(f"{k}: {x} != {y}" for k, (x, y) in d.items()))
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                {
                    "common": len(common),
                    "identical": len(common) - len(diffs),
                    "rtol": args.rtol,
                    "max_rel_diff": worst,
                    "diffs": diffs,
                },
                indent=2,
            )
            + "\n",
            encoding="utf-8",
        )
    return 0 if not diffs and common else 1


if __name__ == "__main__":
    sys.exit(main())
