"""``qpservo bench <eye-in-hand task> --lighting all``: seeded episodes per lighting regime
x perception chain, one table, its JSON and one figure.

A chain is ``segmenter+features[:on]``: ``threshold+mask``, ``threshold+matched`` (the
template matched to the mask, the paper's chain), ``threshold+matched:image`` (matched
to the image's edges within the mask's box), and the same with ``unet``. Each row:
success rate, final lateral / depth / yaw error (mean and worst over the episodes that
report one), convergence time (median / worst over the successful episodes), frames the
chain lost or rejected (of all frames), episodes ended in a safe stop, crashed episodes.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from qpservo.run.port_bench import _f
from qpservo.settings.lighting import LIGHTING_PRESETS

CHAINS = (
    "threshold+mask",
    "threshold+matched",
    "threshold+matched:image",
    "unet+mask",
    "unet+matched",
    "unet+matched:image",
)


def parse_lighting(text: str | None) -> list[str] | None:
    """``all`` | comma-separated preset names | None (the task file's own)."""
    if text is None:
        return None
    names = list(LIGHTING_PRESETS) if text.strip() == "all" else [
        x.strip() for x in text.split(",") if x.strip()
    ]  # fmt: skip
    bad = [n for n in names if n not in LIGHTING_PRESETS]
    if bad or not names:
        raise ValueError(
            f"--lighting: unknown preset(s) {bad}; 'all' or some of {LIGHTING_PRESETS}"
        )
    return names


def parse_chains(text: str) -> list[str]:
    """Comma-separated chains (``segmenter+features``), each one of ``CHAINS``; a chain
    may carry its own episode count (``unet+matched@30``, see :func:`parse_chain_reps`)."""
    return [c for c, _ in parse_chain_reps(text, 1)]


def parse_chain_reps(text: str, reps: int) -> list[tuple[str, int]]:
    """``chain[@N],...`` -> [(chain, episodes per regime)], N defaulting to ``reps``."""
    out = []
    for item in (x.strip() for x in text.split(",") if x.strip()):
        name, at, n = item.partition("@")
        if name not in CHAINS:
            raise ValueError(f"--chains: unknown chain {name!r}; one of {CHAINS}")
        if at and not (n.isdigit() and int(n) > 0):
            raise ValueError(f"--chains: {item!r}: the count after @ must be a positive integer")
        out.append((name, int(n) if at else int(reps)))
    if not out:
        raise ValueError(f"--chains: no chain given; some of {CHAINS}")
    return out


def chain_overrides(chain: str) -> tuple[tuple[str, str], ...]:
    """The task overrides of a chain ``segmenter+features[:on]`` (``on``: what the
    template is matched to, ``mask`` unless given)."""
    seg, rest = chain.split("+")
    feat, _, on = rest.partition(":")
    return (
        ("perception.segmenter", seg),
        ("perception.features", feat),
        ("perception.match.on", on or "mask"),
    )


def _mean_max(vals: list[float]) -> tuple[float | None, float | None]:
    return (float(np.mean(vals)), float(np.max(vals))) if vals else (None, None)


def _errors(reps: Sequence[dict], key: str) -> list[float]:
    return [
        float(r["final_pose_error"][key])
        for r in reps
        if r.get("final_pose_error") and r["final_pose_error"].get(key) is not None
    ]


def aggregate_lighting(results: Sequence[tuple[str, str, str, int, dict]]) -> list[dict]:
    """``results``: (task, regime, chain, seed, report). One row per (task, regime,
    chain), regimes in preset order, chains in ``CHAINS`` order."""
    keys = sorted(
        {(t, g, c) for t, g, c, _, _ in results},
        key=lambda k: (k[0], LIGHTING_PRESETS.index(k[1]), CHAINS.index(k[2])),
    )
    rows = []
    for task, regime, chain in keys:
        sel = [(s, r) for t, g, c, s, r in results if (t, g, c) == (task, regime, chain)]
        reps = [r for _, r in sel]
        conv = [r["convergence_time_s"] for r in reps if r.get("success")]
        per = [r.get("perception") or {} for r in reps]
        rows.append(
            {
                "task": task,
                "regime": regime,
                "chain": chain,
                "episodes": len(reps),
                "success_rate": float(np.mean([bool(r.get("success")) for r in reps])),
                "failed_seeds": sorted(s for s, r in sel if not r.get("success")),
                "lateral_mm": _mean_max(_errors(reps, "lateral_mm")),
                "depth_mm": _mean_max(_errors(reps, "depth_mm")),
                "yaw_deg": _mean_max(_errors(reps, "yaw_deg")),
                "convergence_time_s": (
                    (float(np.median(conv)), float(np.max(conv))) if conv else (None, None)
                ),
                "lost_or_rejected_frames": int(sum(p.get("lost_or_rejected", 0) for p in per)),
                "frames": int(sum(r.get("ticks", 0) for r in reps)),
                "safe_stops": sum(
                    "safe stop" in str(r.get("stop_reason"))
                    or "port lost" in str(r.get("stop_reason"))
                    for r in reps
                ),
                "stop_reasons": sorted({_short(r.get("stop_reason")) for r in reps}),
                "crashed": sum(r.get("status") == "crashed" for r in reps),
                "safety": _safety(reps),
            }
        )
    return rows


def _safety(reps: Sequence[dict]) -> dict:
    """The cell's peak camera speed and joint-speed ratio over its episodes, and how
    many episodes kept every safety bound (``report.safety.within_bounds``)."""
    saf = [r["safety"] for r in reps if r.get("safety")]
    return {
        "peak_camera_speed_m_s": max((x["peak_camera_speed_m_s"] for x in saf), default=None),
        "camera_speed_bound_m_s": saf[0]["camera_speed_bound_m_s"] if saf else None,
        "peak_joint_speed_ratio": max((x["peak_joint_speed_ratio"] for x in saf), default=None),
        "within_bounds": sum(bool(x["within_bounds"]) for x in saf),
        "measured": len(saf),
    }


def _short(reason) -> str:
    s = str(reason)
    return s.split(" (")[0] if s.startswith("port lost") else s.split(":")[0]


def markdown_lighting_table(rows: Sequence[dict]) -> str:
    out = [
        "| regime | chain | episodes | success | lateral mean / max [mm] | depth mean / max [mm] "
        "| yaw mean / max [deg] | t_conv median / max [s] | lost+rejected frames | safe stops "
        "| peak speed [m/s] (bound) | within safety bounds |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ct = r["convergence_time_s"]
        out.append(
            f"| {r['regime']} | {r['chain']} | {r['episodes']} | {100 * r['success_rate']:.0f}% "
            f"| {_f(r['lateral_mm'][0], 3)} / {_f(r['lateral_mm'][1], 3)} "
            f"| {_f(r['depth_mm'][0], 3)} / {_f(r['depth_mm'][1], 3)} "
            f"| {_f(r['yaw_deg'][0], 3)} / {_f(r['yaw_deg'][1], 3)} "
            f"| {_f(ct[0])} / {_f(ct[1])} "
            f"| {r['lost_or_rejected_frames']} / {r['frames']} | {r['safe_stops']} "
            f"| {_speed(r.get('safety'))} | {_within(r.get('safety'))} |"
        )
    return "\n".join(out) + "\n"


def _speed(saf: dict | None) -> str:
    if not saf or saf.get("peak_camera_speed_m_s") is None:
        return "–"
    return f"{saf['peak_camera_speed_m_s']:.3f} ({saf['camera_speed_bound_m_s']:.2f})"


def _within(saf: dict | None) -> str:
    return f"{saf['within_bounds']}/{saf['measured']}" if saf and saf.get("measured") else "–"


def worst_ratio(row: dict, bounds: dict[str, float]) -> float:
    """The row's worst final error over its success bound: max over lateral, depth and
    yaw (where reported) of worst / bound (1 = on the bound; NaN: nothing reported)."""
    vals = [row[k][1] / b for k, b in bounds.items() if row.get(k) and row[k][1] is not None]
    return max(vals) if vals else float("nan")


def plot_lighting_bench(
    path: str | Path,
    rows: Sequence[dict],
    *,
    title: str,
    bounds: dict[str, float] | None = None,
) -> None:
    """Two panels over the regimes, one bar group per chain: success rate, and the worst
    final error over its bound (``bounds``: {lateral_mm, depth_mm, yaw_deg} [mm, deg],
    default 0.5 / 1.0 / 0.5; log scale, the bound at 1)."""
    from qpservo.run.plots import _pyplot

    bounds = bounds or {"lateral_mm": 0.5, "depth_mm": 1.0, "yaw_deg": 0.5}
    plt = _pyplot()
    regimes = [g for g in LIGHTING_PRESETS if any(r["regime"] == g for r in rows)]
    chains = [c for c in CHAINS if any(r["chain"] == c for r in rows)]
    x = np.arange(len(regimes))
    w = 0.8 / max(1, len(chains))
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(max(7.0, 0.9 * len(regimes) + 2), 6.0), dpi=110)
    for k, c in enumerate(chains):
        by = {r["regime"]: r for r in rows if r["chain"] == c}
        succ = [100 * by[g]["success_rate"] if g in by else np.nan for g in regimes]
        ratio = [worst_ratio(by[g], bounds) if g in by else np.nan for g in regimes]
        a1.bar(x + (k - (len(chains) - 1) / 2) * w, succ, w, label=c)
        a2.bar(x + (k - (len(chains) - 1) / 2) * w, ratio, w, label=c)
    a1.set_ylabel("success [%]")
    a1.set_ylim(0, 105)
    a1.legend(fontsize=8, ncol=len(chains))
    b = bounds
    a2.set_ylabel(
        "worst final error / bound\n"
        f"(lateral {b['lateral_mm']} mm, depth {b['depth_mm']} mm, yaw {b['yaw_deg']} deg)",
        fontsize=8,
    )
    a2.set_yscale("log")
    a2.axhline(1.0, color="k", lw=0.8, ls="--")
    for a in (a1, a2):
        a.set_xticks(x, regimes, fontsize=8)
    a1.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
