"""The best final ARI a gate can reach in a novel-opponent experiment when some opponents end their
trials before any step changed the state (docs/results-beyond.md, "What the ARI target asks").

An opponent whose trials end during the opening, before the state first changes (in
``docs/opponent_views_summary.json``: ``first_change_step`` null and an outcome other than
``none``; in the passing task ``chase_ball``), shows a gate nothing before the trial's last
transition: every step but the last is the opening's self-loop, the same under every opponent.
The module selected for most of such a trial's steps (the ARI's per-trial module,
``modlearn.analysis.trial_modules``) is then the one selected before the trial began, which a gate
that keeps its current module without evidence (every gate here) carried over from the trial
before. This script takes the true opponents of each seed's last stage from a novel experiment's
runs and scores an *ideal* gate: every other trial's module is its opponent's own, each blind
trial's module is the previous trial's. The last line is one JSON object: per seed and the mean.

    python benchmarks/ari_bound.py runs/novel29/summary.json [--views docs/opponent_views_summary.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sklearn.metrics import adjusted_rand_score

from modlearn.training import read_metrics

ROOT = Path(__file__).resolve().parents[1]


def blind_opponents(views: dict) -> list[str]:
    """Opponents whose held opening ends the trial before the state changes."""
    return sorted(name for name, v in views["opening"].items()
                  if v["first_change_step"] is None and v["outcome"] != "none")  # fmt: skip


def ideal_modules(opponents: list[str], blind: set[str]) -> list[str]:
    """The ideal gate's per-trial module: the opponent's own, the previous trial's for a blind one."""
    out: list[str] = []
    for op in opponents:
        out.append(out[-1] if op in blind and out else op)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("summary", help="a novel experiment's summary.json")
    ap.add_argument("--views", default=str(ROOT / "docs" / "opponent_views_summary.json"))
    args = ap.parse_args()
    summary = json.loads(Path(args.summary).read_text())
    blind = set(blind_opponents(json.loads(Path(args.views).read_text())))
    last = len(summary["stages"]) - 1
    per_seed = []
    for run_dir in summary["run_dirs"]:
        truth = [r["opponent"] for r in read_metrics(run_dir) if r["stage"] == last]
        per_seed.append(float(adjusted_rand_score(truth, ideal_modules(truth, blind))))
    mean = sum(per_seed) / len(per_seed)
    print(f"blind opponents: {', '.join(sorted(blind))}; ideal gate's final ARI per seed: "
          f"{' '.join(f'{x:.2f}' for x in per_seed)}; mean {mean:.3f} (the runs' own: {summary['final_ari']:.3f})")  # fmt: skip
    print(json.dumps({"blind": sorted(blind), "ideal_final_ari_per_seed": per_seed, "ideal_final_ari": mean,
                      "final_ari": summary["final_ari"]}))  # fmt: skip


if __name__ == "__main__":
    main()
