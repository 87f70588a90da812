"""Tiny components for testing the core without any plugin installed."""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from modlearn import ComponentConfig, Environment, Outcome, Planner, PlanningModel, Predictor, hookimpl
from pydantic import Field


class ToyEnvConfig(ComponentConfig):
    length: int = Field(5, ge=2)
    max_steps: int = Field(30, ge=1)


class ToyEnv(Environment):
    """A corridor: action 1 moves right under 'push', action 0 under 'pull'; reaching the end wins."""

    kind: ClassVar[str] = "toy_corridor"
    Config = ToyEnvConfig
    opponent_policies = ("push", "pull")

    def __init__(self, config: ToyEnvConfig | None = None, **_: Any) -> None:
        super().__init__(config)
        self.n_states = self.config.length
        self.n_actions = 2
        self._rng = np.random.default_rng(0)
        self._policy = "push"
        self._pos = 0
        self._t = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        policy = (options or {}).get("opponent_policy", self._policy)
        if policy not in self.opponent_policies:
            raise ValueError(f"unknown opponent_policy '{policy}'; valid: {', '.join(self.opponent_policies)}")
        self._policy, self._pos, self._t = policy, 0, 0
        return 0, {"outcome": Outcome.NONE, "opponent_policy": policy}

    def step(self, action: int):
        good = 1 if self._policy == "push" else 0
        self._t += 1
        if int(action) == good and self._rng.random() < 0.9:
            self._pos += 1
        done = self._pos >= self.n_states - 1
        trunc = not done and self._t >= self.config.max_steps
        outcome = Outcome.SUCCESS if done else (Outcome.TIMEOUT if trunc else Outcome.NONE)
        return self._pos, float(done), done, trunc, {"outcome": outcome, "opponent_policy": self._policy}


class ToyPredictorConfig(ComponentConfig):
    alpha: float = Field(0.1, gt=0)


class ToyPredictor(Predictor):
    """Dict counts; enough for the core's tests."""

    kind: ClassVar[str] = "toy_counts"
    Config = ToyPredictorConfig

    def __init__(self, config=None, *, n_states: int, n_actions: int, seed: int = 0, **_: Any) -> None:
        super().__init__(config)
        self.n_states, self.n_actions = n_states, n_actions
        self.counts: dict[tuple[int, int], dict[tuple[int, bool], list[float]]] = {}
        self._n = 0

    def update(self, state, action, next_state, reward, terminal) -> None:
        for s, a, s2, r, t in zip(state, action, next_state, reward, terminal, strict=True):
            cell = self.counts.setdefault((int(s), int(a)), {}).setdefault((int(s2), bool(t)), [0.0, 0.0])
            cell[0] += 1
            cell[1] += float(r)
            self._n += 1

    def prob(self, state, action, next_state):
        out = []
        for s, a, s2 in zip(state, action, next_state, strict=True):
            row = self.counts.get((int(s), int(a)), {})
            n = sum(c[0] for c in row.values())
            k = sum(c[0] for (x, _), c in row.items() if x == int(s2))
            out.append((k + self.config.alpha) / (n + self.config.alpha * self.n_states))
        return np.array(out)

    def visits(self, state, action):
        return np.array([sum(c[0] for c in self.counts.get((int(s), int(a)), {}).values())
                         for s, a in zip(state, action, strict=True)])  # fmt: skip

    def planning_model(self) -> PlanningModel:
        rs, ra, ip, ns, pr, rw, tm = [], [], [0], [], [], [], []
        for (s, a), row in sorted(self.counts.items()):
            n = sum(c[0] for c in row.values())
            rs.append(s)
            ra.append(a)
            for (s2, t), (k, rsum) in sorted(row.items()):
                ns.append(s2)
                pr.append(k / n)
                rw.append(rsum / k)
                tm.append(t)
            ip.append(len(ns))
        i = np.int64
        return PlanningModel(self.n_states, self.n_actions, np.array(rs, i), np.array(ra, i), np.array(ip, i),
                             np.array(ns, i), np.array(pr, float), np.array(rw, float), np.array(tm, bool))  # fmt: skip

    @property
    def n_transitions(self) -> int:
        return self._n

    def save(self, path: Path) -> None:
        import json

        rows = [[s, a, s2, t, k, r] for (s, a), row in self.counts.items() for (s2, t), (k, r) in row.items()]
        Path(path).write_text(json.dumps({"format": "toy", "n": [self.n_states, self.n_actions], "rows": rows}))

    @classmethod
    def load(cls, path: Path) -> ToyPredictor:
        import json

        try:
            data = json.loads(Path(path).read_text())
            assert data["format"] == "toy"
        except Exception as exc:
            raise ValueError(f"{path}: not a toy predictor file ({exc})") from None
        p = cls(n_states=data["n"][0], n_actions=data["n"][1])
        for s, a, s2, t, k, r in data["rows"]:
            p.counts.setdefault((s, a), {})[(s2, bool(t))] = [k, r]
            p._n += int(k)
        return p


class ToyPlannerConfig(ComponentConfig):
    gamma: float = Field(0.9, ge=0, lt=1)
    epsilon: float = Field(0.1, ge=0, le=1)


class ToyPlanner(Planner):
    kind: ClassVar[str] = "toy_vi"
    Config = ToyPlannerConfig

    def __init__(self, config=None, *, n_states: int, n_actions: int, seed: int = 0, **_: Any) -> None:
        super().__init__(config)
        self.q = np.zeros((n_states, n_actions))
        self.rng = np.random.default_rng(seed)

    def plan(self, model: PlanningModel) -> None:
        for _ in range(500):
            v = self.q.max(axis=1)
            new = self.q.copy()
            for k in range(model.n_rows):
                e = slice(model.indptr[k], model.indptr[k + 1])
                cont = np.where(model.terminal[e], 0.0, v[model.next_state[e]])
                new[model.row_state[k], model.row_action[k]] = np.sum(model.prob[e] * (model.reward[e] + self.config.gamma * cont))
            if np.abs(new - self.q).max() < 1e-9:
                self.q = new
                break
            self.q = new

    def reseed(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def q_values(self, state: int):
        return self.q[state].copy()

    def act(self, state: int, *, explore: bool = True) -> int:
        if explore and self.rng.random() < self.config.epsilon:
            return int(self.rng.integers(self.q.shape[1]))
        q = self.q[state]
        best = np.flatnonzero(q >= q.max() - 1e-12)
        return int(self.rng.choice(best))


@hookimpl
def modlearn_register_components(registry) -> None:
    registry.add(ToyEnv)
    registry.add(ToyPredictor)
    registry.add(ToyPlanner)
