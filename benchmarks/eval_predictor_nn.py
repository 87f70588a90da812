"""Held-out likelihood and calibration of predictor ``nn`` against predictor ``counts`` on
transitions recorded from the pymunk passing task.

Recording: for each of ``block_left`` and ``block_right``, ``--trials`` trials; half with uniformly
random actions, half with epsilon-greedy play (epsilon 0.2) of a count model + DP planner that
learns online. Every 5th trial is held out. One model of each kind per opponent (as one module
per opponent) is trained online on the other trials, one ``update()`` per trial, in order.

Reported per model: mean negative log-likelihood -log P(s'|s,a) of the held-out transitions,
overall, on the (s, a) pairs the count model saw and on those it never saw; and reliability of
predicted probabilities: for every held-out (s, a), the candidate successors (those observed for
(s, a) in training and the network's top successors) with each model's P, binned; per bin the
mean P against the frequency with which the candidate was the actual s' (ECE = weighted mean gap).

The last line printed is one JSON object. Usage::

    python benchmarks/eval_predictor_nn.py --trials 300 --out /tmp/eval_nn.json
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from modlearn import get_registry
from modlearn_predictor_counts import CountsPredictor
from modlearn_predictor_nn import NeuralPredictor
from modlearn_sim_pymunk import STATE_SHAPE, PassingEnv

S, A = 61_952, 27
BINS = np.array([0.0, 0.01, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9, 1.0 + 1e-9])


def record(opponent: str, n_trials: int, seed: int = 0, epsilon: float = 0.2) -> list[tuple[np.ndarray, ...]]:
    """``n_trials`` trials of (s, a, s2, r, terminal) arrays: even trials uniformly random, odd
    trials epsilon-greedy on a count model + DP planner learning online."""
    env = PassingEnv()
    reg = get_registry()
    planner = reg.build({"kind": "dp", "gamma": 0.9, "epsilon": epsilon}, "planner", n_states=S, n_actions=A, seed=seed)
    model = CountsPredictor(n_states=S, n_actions=A, seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n_trials):
        s, _ = env.reset(seed=seed * 100_000 + k, options={"opponent_policy": opponent})
        rows = []
        while True:
            a = int(rng.integers(A)) if k % 2 == 0 else planner.act(s)
            s2, r, term, trunc, _ = env.step(a)
            rows.append((s, a, s2, r, term))
            s = s2
            if term or trunc:
                break
        cols = [np.array(c) for c in zip(*rows, strict=True)]
        trial = (cols[0].astype(np.int64), cols[1].astype(np.int64), cols[2].astype(np.int64),
                 cols[3].astype(float), cols[4].astype(bool))  # fmt: skip
        model.update(*trial)
        planner.plan(model.planning_model())
        out.append(trial)
    env.close()
    return out


def cat(trials):
    return tuple(np.concatenate(c) for c in zip(*trials, strict=True))


def nll(p: np.ndarray) -> float:
    return float(-np.mean(np.log(p))) if len(p) else float("nan")


def reliability(p: np.ndarray, hit: np.ndarray) -> dict:
    idx = np.digitize(p, BINS) - 1
    rows, gap = [], 0.0
    for b in range(len(BINS) - 1):
        sel = idx == b
        if sel.any():
            mp, fr = float(p[sel].mean()), float(hit[sel].mean())
            rows.append({"bin": [float(BINS[b]), float(min(BINS[b + 1], 1.0))], "n": int(sel.sum()),
                         "mean_p": round(mp, 4), "freq": round(fr, 4)})  # fmt: skip
            gap += sel.sum() * abs(mp - fr)
    return {"ece": round(gap / max(len(p), 1), 4), "bins": rows}


def evaluate(train, test, nn_cfg: dict) -> dict:
    counts = CountsPredictor(n_states=S, n_actions=A, seed=0)
    nn = NeuralPredictor(NeuralPredictor.Config(**nn_cfg), n_states=S, n_actions=A, seed=0, state_shape=STATE_SHAPE)
    t0 = time.perf_counter()
    for tr in train:
        counts.update(*tr)
    t_counts = time.perf_counter() - t0
    t0 = time.perf_counter()
    for tr in train:
        nn.update(*tr)
    t_nn = time.perf_counter() - t0
    s, a, s2, _, _ = cat(test)
    seen = counts.visits(s, a) > 0
    pc, pn, pq = counts.prob(s, a, s2), nn.prob(s, a, s2), nn.network_prob(s, a, s2)
    res = {"n_train": counts.n_transitions, "n_test": len(s), "unseen_pair_share": round(float(1 - seen.mean()), 4),
           "train_seconds": {"counts": round(t_counts, 2), "nn": round(t_nn, 2)}, "nll": {}}  # fmt: skip
    for name, p in (("counts", pc), ("nn", pn), ("nn_network_only", pq)):
        res["nll"][name] = {"all": round(nll(p), 4), "seen_pairs": round(nll(p[seen]), 4),
                            "unseen_pairs": round(nll(p[~seen]), 4)}  # fmt: skip
    # calibration over a common candidate set per held-out transition
    tr = counts.experience()
    obs: dict[int, set[int]] = {}
    for k, x in zip((tr["s"].astype(np.int64) * A + tr["a"]).tolist(), tr["s2"].tolist(), strict=True):
        obs.setdefault(k, set()).add(x)
    row, ns, _, _, _ = nn.network_successors(s, a)
    cand: list[set[int]] = [set(obs.get(int(k), ())) for k in (s * A + a).tolist()]
    for r_i, x in zip(row.tolist(), ns.tolist(), strict=True):
        cand[r_i].add(x)
    ci = np.array([i for i, c in enumerate(cand) for _ in c], np.int64)
    cs = np.array([x for c in cand for x in sorted(c)], np.int64)
    hit = cs == s2[ci]
    res["calibration"] = {}
    res["top1_accuracy"] = {}
    for name, model in (("counts", counts), ("nn", nn)):
        p = model.prob(s[ci], a[ci], cs)
        res["calibration"][name] = reliability(p, hit)
        seen_c = seen[ci]
        res["calibration"][name + "_seen_pairs"] = {"ece": reliability(p[seen_c], hit[seen_c])["ece"]}
        res["calibration"][name + "_unseen_pairs"] = {"ece": reliability(p[~seen_c], hit[~seen_c])["ece"]}
        best = np.full(len(s), -1.0)
        arg = np.zeros(len(s), bool)
        order = np.lexsort((p, ci))  # by transition, ascending p: the last per transition is its top-1
        last = np.r_[ci[order][1:] != ci[order][:-1], True]
        top = order[last]
        best[ci[top]] = p[top]
        arg[ci[top]] = hit[top]
        res["top1_accuracy"][name] = round(float(arg.mean()), 4)
    res["nn_train_steps"] = nn.train_steps
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=300, help="trials recorded per opponent")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="also write the JSON here")
    ap.add_argument("--set", action="append", default=[], help="nn config field=value (JSON value)")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    nn_cfg = {}
    for item in args.set:
        k, v = item.split("=", 1)
        nn_cfg[k] = json.loads(v)
    out = {"trials_per_opponent": args.trials, "nn_config": nn_cfg, "opponents": {}}
    for opp in ("block_left", "block_right"):
        t0 = time.perf_counter()
        trials = record(opp, args.trials, seed=args.seed)
        t_rec = time.perf_counter() - t0
        test = [t for i, t in enumerate(trials) if i % 5 == 4]
        train = [t for i, t in enumerate(trials) if i % 5 != 4]
        res = evaluate(train, test, nn_cfg)
        res["record_seconds"] = round(t_rec, 1)
        out["opponents"][opp] = res
        n = res["nll"]
        print(f"{opp}: train {res['n_train']} test {res['n_test']} (unseen pairs {res['unseen_pair_share']:.1%})")
        for name, v in n.items():
            print(f"  NLL {name:16s} all {v['all']:.3f}  seen {v['seen_pairs']:.3f}  unseen {v['unseen_pairs']:.3f}")
        for name in ("counts", "nn"):
            print(
                f"  ECE {name:6s} {res['calibration'][name]['ece']:.4f}  top-1 accuracy {res['top1_accuracy'][name]:.3f}"
            )
    text = json.dumps(out)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(json.dumps(out, indent=1))
    print(text)


if __name__ == "__main__":
    main()
