"""Two defaults side by side, per group of ten seeds: Fig. 7's stage 3 (`multi_sched`, `oracle_sched`,
each with its lowest seed), the stage-3 target's margin, `multi_sched`'s stages 2 and 1, `mono_sched`'s
stages 2 and 3, and the base learner's runs that learn, from the summaries `modlearn experiment fig7`
and `modlearn experiment base` wrote.

    python benchmarks/fig7_groups.py --before OLD_FIG7.json ... --after NEW_FIG7.json ... \
        --base-before OLD_BASE.json ... --base-after NEW_BASE.json ...

Only the seeds every summary set has are compared, in groups of ten from the lowest; the last row
is all of them. Prints a markdown table, the seeds whose stage 3 is below 0.85 under each, and
last one JSON object with the same figures.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def _stages(paths: list[Path]) -> dict[tuple[str, int, int], float]:
    out = {}
    for p in paths:
        d = json.loads(p.read_text(encoding="utf-8"))
        for cond, v in d["conditions"].items():
            for k, st in enumerate(v["stages"]):
                for i, x in enumerate(st["success_per_seed"]):
                    out[(cond, k, d["first_seed"] + i)] = x
    return out


def _learned(paths: list[Path]) -> dict[tuple[int, str], bool]:
    out = {}
    for p in paths:
        for r in json.loads(p.read_text(encoding="utf-8"))["runs"]:
            out[(r["seed"], r["opponent"])] = bool(r["learned"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for name in ("before", "after", "base-before", "base-after"):
        ap.add_argument(f"--{name}", nargs="+", type=Path, required=True)
    args = ap.parse_args()
    try:
        old, new = _stages(args.before), _stages(args.after)
        ob, nb = _learned(args.base_before), _learned(args.base_after)
    except (OSError, ValueError, KeyError) as exc:
        raise SystemExit(f"fig7_groups: cannot read the summaries ({exc})") from None
    seeds = sorted({s for (c, k, s) in old if c == "multi_sched"} & {s for (c, k, s) in new if c == "multi_sched"}
                   & {s for s, _ in ob} & {s for s, _ in nb})  # fmt: skip
    if not seeds:
        raise SystemExit("fig7_groups: the summaries have no seed in common")
    groups = [seeds[i:i + 10] for i in range(0, len(seeds), 10)] + ([seeds] if len(seeds) > 10 else [])

    def mean(d: dict, c: str, k: int, g: list[int]) -> float:
        return sum(d[c, k, s] for s in g) / len(g)

    def low(d: dict, c: str, k: int, g: list[int]) -> float:
        return min(d[c, k, s] for s in g)

    def learned(d: dict, g: list[int]) -> int:
        members = set(g)
        return sum(v for (s, _o), v in d.items() if s in members)

    print("| seeds | `multi_sched` stage 3 (lowest seed) | `oracle_sched` stage 3 (lowest seed) | margin (`multi_sched` "
          "- 0.95 x oracle) | `multi_sched` stage 2 | stage 1 | `mono_sched` stage 2 / 3 | base learner runs that learn |")
    print("|---|---|---|---|---|---|---|---|")
    rows: list[dict[str, Any]] = []
    for g in groups:
        r = {"seeds": [g[0], g[-1]]}
        for name, d in (("before", old), ("after", new)):
            r[name] = {"multi_3": mean(d, "multi_sched", 2, g), "multi_3_low": low(d, "multi_sched", 2, g),
                       "oracle_3": mean(d, "oracle_sched", 2, g), "oracle_3_low": low(d, "oracle_sched", 2, g),
                       "multi_2": mean(d, "multi_sched", 1, g), "multi_1": mean(d, "multi_sched", 0, g),
                       "mono_2": mean(d, "mono_sched", 1, g), "mono_3": mean(d, "mono_sched", 2, g)}  # fmt: skip
            r[name]["margin"] = r[name]["multi_3"] - 0.95 * r[name]["oracle_3"]
        r["before"]["base"], r["after"]["base"], r["base_runs"] = learned(ob, g), learned(nb, g), 2 * len(g)
        rows.append(r)
        a, b = r["before"], r["after"]
        label = f"**{g[0]}-{g[-1]}**" if len(g) > 10 else f"{g[0]}-{g[-1]}"  # the last row: all the seeds
        print(f"| {label} | {a['multi_3']:.3f} -> {b['multi_3']:.3f} ({a['multi_3_low']:.2f} -> {b['multi_3_low']:.2f}) | "
              f"{a['oracle_3']:.3f} -> {b['oracle_3']:.3f} ({a['oracle_3_low']:.2f} -> {b['oracle_3_low']:.2f}) | "
              f"{a['margin']:+.3f} -> {b['margin']:+.3f} | {a['multi_2']:.3f} -> {b['multi_2']:.3f} | "
              f"{a['multi_1']:.3f} -> {b['multi_1']:.3f} | {a['mono_2']:.3f} / {a['mono_3']:.3f} -> "
              f"{b['mono_2']:.3f} / {b['mono_3']:.3f} | {a['base']} -> {b['base']} of {r['base_runs']} |")
    traps = {name: {c: [[s, d[c, 2, s]] for s in seeds if d[c, 2, s] < 0.85] for c in ("multi_sched", "oracle_sched")}
             for name, d in (("before", old), ("after", new))}  # fmt: skip
    for name, t in traps.items():
        print(f"stage 3 below 0.85, {name}: " + "; ".join(f"{c} {', '.join(f'{s} ({x:.2f})' for s, x in v) or 'none'}"
                                                        for c, v in t.items()))  # fmt: skip
    print(json.dumps({"groups": rows, "stage3_below_0.85": traps}))


if __name__ == "__main__":
    main()
