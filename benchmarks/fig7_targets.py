"""Issue 18's targets from the summaries that `modlearn experiment fig7` and `modlearn experiment
base` wrote, per group of seeds (by default the first ten, the next ten and all of them).

    python benchmarks/fig7_targets.py docs/fig7_summary.json --base docs/base_summary.json

Prints one markdown table per seed group (the target, the figure(s) it is judged on, met or not)
and, last, one JSON object with every figure. Conditions missing from the summary are skipped.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def _mean(values: list[float]) -> float:
    return sum(values) / len(values)


def _stage(cond: dict[str, Any], i: int, idx: list[int]) -> float:
    return _mean([cond["stages"][i]["success_per_seed"][j] for j in idx])


def _half(cond: dict[str, Any], idx: list[int]) -> float:
    return _mean([cond["second_half"]["success_per_seed"][j] for j in idx])


def targets(summary: dict[str, Any], idx: list[int], base: dict[str, Any] | None) -> list[dict[str, Any]]:
    """The targets for the seeds at positions ``idx`` of the summary's per-seed lists."""
    c = summary["conditions"]
    rows: list[dict[str, Any]] = []

    def row(target: str, figures: dict[str, Any], met: bool | None) -> None:
        rows.append({"target": target, "figures": figures, "met": met})

    if base is not None:
        seeds = {summary["first_seed"] + j for j in idx}
        runs = [r for r in base["runs"] if r["seed"] in seeds]
        k = sum(r["success"] >= base["threshold"] for r in runs)
        row("base learner: >= 90% of (seed, blocker) runs reach >= 0.9 over trials 150-249",
            {"runs_reaching": k, "runs": len(runs), "fraction": k / len(runs) if runs else None},
            bool(runs) and k / len(runs) >= 0.9)  # fmt: skip
    if "multi_sched" in c and "oracle_sched" in c:
        m3, o3 = _stage(c["multi_sched"], 2, idx), _stage(c["oracle_sched"], 2, idx)
        row("multi_sched stage 3 >= 0.85 and >= 0.95 x oracle_sched stage 3",
            {"multi_sched": m3, "oracle_sched": o3, "0.95 x oracle": 0.95 * o3}, m3 >= 0.85 and m3 >= 0.95 * o3)
        m2, o2 = _stage(c["multi_sched"], 1, idx), _stage(c["oracle_sched"], 1, idx)
        row("multi_sched stage 2 >= 0.9 x oracle_sched stage 2",
            {"multi_sched": m2, "oracle_sched": o2, "0.9 x oracle": 0.9 * o2}, m2 >= 0.9 * o2)
    if "mono_sched" in c:
        s1, s2, s3 = (_stage(c["mono_sched"], i, idx) for i in range(3))
        row("mono_sched drops by >= 0.2 in stage 2 and sits near 0.5 (within 0.1) in stage 3",
            {"stage 1": s1, "stage 2": s2, "drop": s1 - s2, "stage 3": s3}, s1 - s2 >= 0.2 and abs(s3 - 0.5) <= 0.1)
    if "multi_nosched" in c and "multi_sched" in c:
        n, m3 = _half(c["multi_nosched"], idx), _stage(c["multi_sched"], 2, idx)
        row("multi_nosched over trials 500-999 at least 0.15 below multi_sched stage 3",
            {"multi_nosched": n, "multi_sched stage 3": m3, "difference": m3 - n}, m3 - n >= 0.15)
    if "multi_sched" in c:
        mods = [c["multi_sched"]["final_modules"][j] for j in idx]
        k = sum(m == 2 for m in mods)
        row("multi_sched: exactly 2 modules in >= 90% of seeds",
            {"seeds_with_2": k, "seeds": len(idx), "final_modules": mods}, k >= 0.9 * len(idx))
        acc = [c["multi_sched"]["stage3_selection_accuracy_per_seed"][j] for j in idx]
        acc = [a for a in acc if a is not None]
        row("multi_sched stage-3 per-step selection accuracy >= 0.95",
            {"mean": _mean(acc) if acc else None, "seeds_measured": len(acc)}, bool(acc) and _mean(acc) >= 0.95)
    if "multi_nosched_bayes" in c and "oracle_sched" in c:
        n, o3 = _half(c["multi_nosched_bayes"], idx), _stage(c["oracle_sched"], 2, idx)
        row("stretch: multi_nosched_bayes over trials 500-999 >= 0.9 x oracle_sched stage 3",
            {"multi_nosched_bayes": n, "0.9 x oracle": 0.9 * o3}, n >= 0.9 * o3)
    return rows


def _fmt(figures: dict[str, Any]) -> str:
    def one(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.3f}"
        if isinstance(v, list):
            return " ".join(map(str, v))
        return str(v)

    return "; ".join(f"{k} {one(v)}" for k, v in figures.items())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("summary", type=Path, help="a summary.json of modlearn experiment fig7")
    ap.add_argument("--base", type=Path, help="a summary.json of modlearn experiment base")
    ap.add_argument("--group", type=int, default=10, help="seeds per group (and one group of all)")
    args = ap.parse_args()
    try:
        summary = json.loads(args.summary.read_text())
        base = json.loads(args.base.read_text()) if args.base else None
    except (OSError, json.JSONDecodeError) as exc:
        raise SystemExit(f"fig7_targets: {exc}") from None
    n, first = summary["seeds"], summary["first_seed"]
    groups = [list(range(i, min(i + args.group, n))) for i in range(0, n, args.group)]
    if len(groups) > 1:
        groups.append(list(range(n)))
    out = {}
    for idx in groups:
        name = f"seeds {first + idx[0]}-{first + idx[-1]}"
        rows = targets(summary, idx, base)
        out[name] = rows
        print(f"\n{name}\n\n| target | figures | met |\n|---|---|---|")
        for r in rows:
            print(f"| {r['target']} | {_fmt(r['figures'])} | {'yes' if r['met'] else 'no'} |")
    print()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
