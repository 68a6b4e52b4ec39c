"""Two bench folders episode by episode (e.g. the same bench with --executor pool and ray):
which episodes differ in any report field other than wall-clock timings.

    python benchmarks/compare_benches.py runs/bench-pool runs/bench-ray [--json PATH]
        [--ignore FIELD ...]

``--ignore``: report fields one side does not have (e.g. ``frames_skipped``, new on a
branch) or that are known to differ; listed in the output.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

#: report fields measured in wall time (they differ between any two runs)
WALL = ("wall", "time_split_s", "_ms", "tick_", "render", "qp_", "perception_s", "clock", "loop_s")


def _flat(d: dict, prefix: str = "", ignore: tuple[str, ...] = ()) -> dict:
    out: dict = {}
    for k, v in d.items():
        name = prefix + k
        if any(w in name for w in WALL) or name in ignore:
            continue
        out.update(_flat(v, name + ".", ignore) if isinstance(v, dict) else {name: v})
    return out


def _episodes(folder: str) -> dict[tuple, dict]:
    rows = json.loads((Path(folder) / "episodes.json").read_text())
    keys = ("pair", "trial", "rep", "controller", "seed")
    return {tuple(e["job"][k] for k in keys): e["report"] for e in rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--json", default=None)
    ap.add_argument("--ignore", nargs="*", default=[], help="report fields left out")
    args = ap.parse_args()
    ignore = tuple(args.ignore)
    if ignore:
        print(f"fields left out: {', '.join(ignore)}")
    A, B = _episodes(args.a), _episodes(args.b)
    rows = []
    for key in sorted(set(A) | set(B), key=str):
        fa, fb = _flat(A.get(key, {}), ignore=ignore), _flat(B.get(key, {}), ignore=ignore)
        diff = sorted(x for x in set(fa) | set(fb) if fa.get(x) != fb.get(x))
        rows.append({"episode": list(key), "status": [A.get(key, {}).get("status"),
                     B.get(key, {}).get("status")], "differing": diff})  # fmt: skip
        print(f"{key}: {rows[-1]['status']}  differing fields: {len(diff)} {diff[:5]}")
    same = sum(not r["differing"] for r in rows)
    print(f"{same} of {len(rows)} episodes identical (wall-clock timings aside)")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2), encoding="utf-8")


if __name__ == "__main__":
    main()
