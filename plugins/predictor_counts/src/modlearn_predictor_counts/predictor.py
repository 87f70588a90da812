"""The count forward model of paper section 3.1.

Every transition (s, a, s', r, terminal) is kept in a log ("we simply store all experiences") and
folded into sparse count tables, from which

    P(s'|s,a)   = n(s,a,s') / n(s,a)                      (eq. 1)
    R(s,a,s')   = sum of r over n(s,a,s') / n(s,a,s')     (eq. 2)

Nothing of size S x A x S is ever allocated: the tables hold only the (s, a) pairs and the
(s, a, s', terminal) edges that were observed, sorted by an integer key, so that the planning
model is a slice-free view of them in CSR order.

Terminal outcomes are edges of their own (the key has a terminal bit): reaching s' and ending the
trial is a different outcome from reaching s' and going on, and the planner sees both.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import numpy as np
from modlearn import ComponentConfig, PlanningModel, Predictor, Score, Transition, transition_batch
from modlearn.io import FileFormatError, read_arrays, write_arrays
from pydantic import Field

#: The format name of a saved model (a :func:`modlearn.io.write_arrays` container).
FORMAT_NAME = "modlearn-predictor_counts"
#: Version of its contents written by :meth:`CountsPredictor.save` (1: a file of its own, before
#: the container; it rebuilt the reward moments from the float32 log, in int32 keys).
FORMAT_VERSION = 2

_KERNELS = []  # the kernels module once imported (numba is imported with it, on first use)


def _kernels():
    if not _KERNELS:
        from modlearn_predictor_counts import kernels

        _KERNELS.append(kernels)
    return _KERNELS[0]


class _Log:
    """Growable column arrays of raw transitions, compact dtypes."""

    def __init__(self, n_states: int, n_actions: int, capacity: int = 1024) -> None:
        self.dtypes = {
            "s": np.int32 if n_states < 2**31 else np.int64,
            "a": np.uint8 if n_actions <= 2**8 else (np.uint16 if n_actions <= 2**16 else np.int64),
            "s2": np.int32 if n_states < 2**31 else np.int64,
            "r": np.float32,
            "term": np.bool_,
        }
        self.cols = {k: np.empty(capacity, dt) for k, dt in self.dtypes.items()}
        self.n = 0

    def reserve(self, m: int) -> None:
        """Make room for ``m`` more transitions (the capacity at least doubles when it grows)."""
        need = self.n + m
        cap = len(self.cols["s"])
        if need > cap:
            cap = max(need, 2 * cap)
            for k, arr in self.cols.items():
                grown = np.empty(cap, arr.dtype)
                grown[: self.n] = arr[: self.n]
                self.cols[k] = grown

    def append(self, **cols: np.ndarray) -> None:
        """Append columns (what :meth:`CountsPredictor.load` restores; an update's batch is
        written by :func:`kernels.update`)."""
        m = len(cols["s"])
        self.reserve(m)
        for k, v in cols.items():
            self.cols[k][self.n : self.n + m] = v
        self.n += m

    def view(self, name: str) -> np.ndarray:
        return self.cols[name][: self.n]

    @property
    def nbytes(self) -> int:
        return sum(arr.nbytes for arr in self.cols.values())


def _find(table_keys: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions of ``keys`` in the sorted ``table_keys`` and whether each is there (a missing
    key's position is where it would be inserted)."""
    pos = np.searchsorted(table_keys, keys)
    found = np.zeros(len(keys), bool)
    inside = pos < len(table_keys)
    found[inside] = table_keys[pos[inside]] == keys[inside]
    return pos, found


class CountsPredictor(Predictor):
    """Predictor ``counts``: maximum-likelihood counts for planning, a prior for the gate.

    ``prob()`` (what the gate sees) smooths eq. 1 with a prior so that it is never 0:

    * ``prior="dirichlet"``: P = (n(s,a,s') + m/S) / (n(s,a) + m), a symmetric Dirichlet with total
      pseudo-count ``m = prior_mass`` spread over the S successors;
    * ``prior="floor"``: P = (1 - S*f) n(s,a,s')/n(s,a) + f, a mixture with the uniform law that
      puts every successor at least at ``f = floor``.

    A never-seen (s, a) gets ``unseen_pair_prob`` (default 1/S, the prior's mean) and
    ``visits() == 0``, so a caller can tell novelty from a bad prediction. ``planning_model()`` is
    the unsmoothed estimate (eq. 1, 2) of the seen pairs only.
    """

    kind = "counts"

    class Config(ComponentConfig):
        prior: Literal["dirichlet", "floor"] = Field(
            "dirichlet", description="smoothing of prob(): a Dirichlet pseudo-count or a floor"
        )
        prior_mass: float = Field(
            1.0, gt=0, description="dirichlet: total pseudo-count over all successors of a (s, a)"
        )
        floor: float = Field(1e-7, gt=0, lt=1, description="floor: the least prob() of a successor of a seen (s, a)")
        reward_scale: float = Field(
            0.05, gt=0, description="transition_prob: rewards this close to an edge's usual reward are not a surprise"
        )
        unseen_pair_prob: float | None = Field(
            None, gt=0, le=1, description="prob() of any s' for a never-seen (s, a); default 1/n_states"
        )

    def __init__(self, config: Config | None = None, *, n_states: int, n_actions: int, seed: int = 0,
                 **context: Any) -> None:  # fmt: skip
        super().__init__(config)
        cfg = self.config
        if n_states < 1 or n_actions < 1:
            raise ValueError(f"CountsPredictor: n_states and n_actions must be >= 1, got {n_states}, {n_actions}")
        if cfg.prior == "floor" and cfg.floor * n_states >= 1:
            raise ValueError(f"CountsPredictor: floor * n_states = {cfg.floor * n_states} must be < 1")
        self.n_states = int(n_states)
        self.n_actions = int(n_actions)
        self.seed = int(seed)
        S = self.n_states
        self._p_unseen = float(cfg.unseen_pair_prob) if cfg.unseen_pair_prob is not None else 1.0 / S
        # eq. 1's prior (kernels.smooth): dirichlet P = (c + m/S) / (n + m), floor P = (1 - S*f) c/n + f;
        # the kernels take both forms' constants, the unused ones 0
        self._dirichlet = cfg.prior == "dirichlet"
        self._alpha = cfg.prior_mass / S if self._dirichlet else 0.0
        self._mass = cfg.prior_mass if self._dirichlet else 0.0
        self._floor = 0.0 if self._dirichlet else cfg.floor
        self._mix = 0.0 if self._dirichlet else 1.0 - cfg.floor * S
        self._scale2 = cfg.reward_scale**2
        self._log = _Log(S, self.n_actions)
        # The tables, sorted by key, as 2-D arrays whose rows are their columns (kernels.py; the
        # properties below name the rows). Pairs keyed s*A+a: n(s,a) and the outcomes (s', terminal)
        # seen exactly once there (Good-Turing's n1). Edges keyed ((s*A+a)*S+s')*2+terminal:
        # n(s,a,s',terminal); the sum of rewards as each batch added it (eq. 2's, for planning);
        # the sum of rewards and of their squares added one transition at a time in arrival order
        # (the reward moments of transition_prob). The two sums are equal up to the order of float
        # additions within a batch; each keeps its own order so that results stay what they were.
        self._pairs = np.zeros((3, 0), np.int64)
        self._edges = np.zeros((2, 0), np.int64)
        self._sums = np.zeros((3, 0), np.float64)
        # the planning model's prob and reward of these tables (eq. 1, 2; kernels.model), new at each update
        self._edge_model = np.zeros((2, 0), np.float64)
        self._model: PlanningModel | None = None
        self._structure: tuple | None = None  # cached (row_state, row_action, indptr, next_state, terminal)

    # the tables' rows (views; the order of kernels.py's KEY, N, SINGLE / KEY, COUNT / BATCH_SUM, RSUM, RSUM2)
    _rkey = property(lambda self: self._pairs[0], doc="pair keys s*A+a, sorted")
    _rn = property(lambda self: self._pairs[1], doc="n(s, a)")
    _rsingle = property(lambda self: self._pairs[2], doc="outcomes (s', terminal) seen once at (s, a)")
    _ekey = property(lambda self: self._edges[0], doc="edge keys ((s*A+a)*S+s')*2+terminal, sorted")
    _ecount = property(lambda self: self._edges[1], doc="n(s, a, s', terminal)")
    _ersum = property(lambda self: self._sums[0], doc="reward sum, batch by batch (eq. 2's)")
    _rsum = property(lambda self: self._sums[1], doc="reward sum, one transition at a time")
    _rsum2 = property(lambda self: self._sums[2], doc="sum of squared rewards, one transition at a time")

    # --- experience ---------------------------------------------------------------------------

    def update(self, state, action, next_state, reward, terminal) -> None:
        s, a, s2, r, t = transition_batch("CountsPredictor.update", self.n_states, self.n_actions, state, action, next_state,
                                          reward, terminal)  # fmt: skip
        if len(s) == 0:
            return
        # one kernel (kernels.update): the batch into the log, the tables and the model's prob and reward
        # as new arrays, the float sums in the order described there
        log = self._log
        log.reserve(len(s))
        self._pairs, self._edges, self._sums, self._edge_model, new_keys = _kernels().update(
            *log.cols.values(), log.n, self._pairs, self._edges, self._sums, s, a, s2, r, t, self.n_states, self.n_actions
        )
        log.n += len(s)
        self._model = None
        if new_keys:
            self._structure = None

    @property
    def n_transitions(self) -> int:
        return self._log.n

    def experience(self) -> dict[str, np.ndarray]:
        """The stored transitions, in arrival order (read-only views)."""
        out = {}
        for k in ("s", "a", "s2", "r", "term"):
            v = self._log.view(k)
            v.flags.writeable = False
            out[k] = v
        return out

    # --- the gate's view ------------------------------------------------------------------------

    def prob(self, state, action, next_state) -> np.ndarray:
        pair = np.asarray(state, np.int64) * self.n_actions + np.asarray(action, np.int64)
        i, seen = _find(self._rkey, pair)
        base = (pair * self.n_states + np.asarray(next_state, np.int64)) * 2  # the successor, both terminal bits
        c = self._count(base) + self._count(base + 1)
        out = np.full(len(pair), self._p_unseen)
        out[seen] = self._smooth(c[seen].astype(np.float64), self._rn[i[seen]].astype(np.float64))
        return out

    def _smooth(self, c, n):
        """Eq. 1 with the prior: counts c of s' out of n visits of (s, a), n > 0 (float arrays)."""
        return _kernels().smooth(c, n, self._dirichlet, self._alpha, self._mass, self._mix, self._floor)

    def _count(self, ekey: np.ndarray) -> np.ndarray:
        """n(s, a, s', terminal) of each edge key (0 for an edge never seen)."""
        j, found = _find(self._ekey, ekey)
        out = np.zeros(len(ekey), np.int64)
        out[found] = self._ecount[j[found]]
        return out

    def visits(self, state, action) -> np.ndarray:
        pair = np.asarray(state, np.int64) * self.n_actions + np.asarray(action, np.int64)
        i, seen = _find(self._rkey, pair)
        out = np.zeros(len(pair), np.int64)
        out[seen] = self._rn[i[seen]]
        return out

    def transition_prob(self, state, action, next_state, terminal, reward=None) -> np.ndarray:
        """Eq. 1 for the outcome (s', terminal), with the prior of :meth:`prob`; with ``reward``,
        times how usual the reward is on that edge: the two-sided tail probability of a normal law
        with the edge's mean and variance of rewards (plus ``reward_scale``^2), at least
        1 / (2 (n + 1)) for an edge seen n times (1 on an edge never seen)."""
        pair = np.asarray(state, np.int64) * self.n_actions + np.asarray(action, np.int64)
        i, seen = _find(self._rkey, pair)
        ekey = (pair * self.n_states + np.asarray(next_state, np.int64)) * 2 + np.asarray(terminal, np.int64)
        j, edge = _find(self._ekey, ekey)
        ne = np.zeros(len(pair), np.int64)
        ne[edge] = self._ecount[j[edge]]
        out = np.full(len(pair), self._p_unseen)
        out[seen] = self._smooth(ne[seen].astype(np.float64), self._rn[i[seen]].astype(np.float64))
        if reward is not None:
            r = np.asarray(reward, np.float64)
            usual = _kernels().usual
            for k in np.flatnonzero(edge).tolist():  # an edge seen is a pair seen
                jk = j.item(k)
                out[k] *= usual(r.item(k), ne.item(k), self._rsum.item(jk), self._rsum2.item(jk), self._scale2)
        return out

    def novelty(self, state, action) -> np.ndarray:
        """Good-Turing's unseen mass with one added observation: (n1 + 1) / (n + 1), n1 the
        outcomes (s', terminal) seen exactly once at (s, a) out of n visits; 1 for a never-seen pair."""
        pair = np.asarray(state, np.int64) * self.n_actions + np.asarray(action, np.int64)
        i, seen = _find(self._rkey, pair)
        n1, n = np.zeros(len(pair)), np.zeros(len(pair))
        n1[seen], n[seen] = self._rsingle[i[seen]], self._rn[i[seen]]
        return (n1 + 1.0) / (n + 1.0)

    def score(self, t: Transition) -> Score:
        """The gate's view of one transition: :meth:`transition_prob` with its reward,
        :meth:`visits`, :meth:`novelty` and the probability of no change P(s, not terminal | s, a),
        computed as those methods do, by one kernel (:func:`kernels.score`) with three binary
        searches in the same tables (the learner calls it once per module per step)."""
        return Score(*_kernels().score(
            self._pairs, self._edges, self._sums, self.n_states, self.n_actions, int(t.state), int(t.action),
            int(t.next_state), bool(t.terminal), float(t.reward), self._p_unseen, self._dirichlet, self._alpha,
            self._mass, self._mix, self._floor, self._scale2,
        ))  # fmt: skip

    # --- the planner's view ---------------------------------------------------------------------

    def planning_model(self) -> PlanningModel:
        """Eq. 1 and 2 over the seen pairs, rows sorted by s*A+a; cached until the next update.

        The arrays of a returned model are never modified afterwards (a new update builds new
        arrays), so a planner may keep the previous model to compare with.
        """
        if self._model is not None:
            return self._model
        S, A = self.n_states, self.n_actions
        if self._structure is None:
            ekey = self._ekey
            erow = ekey // (2 * S)
            E, K = len(ekey), len(self._rkey)
            starts = np.flatnonzero(erow[1:] != erow[:-1]) + 1
            indptr = np.empty(K + 1, np.int64)
            indptr[0], indptr[-1] = 0, E
            indptr[1:-1] = starts
            row_state = self._rkey // A
            # x % n as x - (x // n) * n: numpy's int64 modulo is several times slower
            self._structure = (
                row_state,
                self._rkey - row_state * A,
                indptr,
                (ekey >> 1) - erow * S,
                (ekey & 1).astype(bool),
            )
        row_state, row_action, indptr, next_state, terminal = self._structure
        model = self._edge_model  # eq. 1 and 2 (prob, reward), computed by the update (kernels.model)
        self._model = PlanningModel(S, A, row_state, row_action, indptr, next_state, model[0], model[1], terminal,
                                    row_visits=self._rn)  # fmt: skip
        return self._model

    # --- memory ---------------------------------------------------------------------------------

    def nbytes(self) -> dict[str, int]:
        """Bytes held, by part: the log's arrays (``log``; ``log_used`` of them hold transitions),
        the count tables, the planning model's arrays (its prob and reward, its structure when cached;
        all numpy arrays, exactly)."""
        tables = self._pairs.nbytes + self._edges.nbytes + self._sums.nbytes
        model = self._edge_model.nbytes  # kept with the tables, built by the update
        if self._structure is not None:
            model += sum(x.nbytes for x in self._structure)
        return {
            "log": self._log.nbytes,
            "log_used": self._log.n * 14,
            "tables": tables,
            "model_cache": model,
        }

    # --- files ----------------------------------------------------------------------------------

    def _arrays(self) -> dict[str, np.ndarray]:
        out = {f"log_{k}": self._log.view(k) for k in ("s", "a", "s2", "r", "term")}
        out.update(rkey=self._rkey, rn=self._rn, ekey=self._ekey, ecount=self._ecount, ersum=self._ersum,
                   rsum=self._rsum, rsum2=self._rsum2)  # fmt: skip
        return out

    def save(self, path: Path) -> None:
        """One file (:func:`modlearn.io.write_arrays`, written atomically): the experience log,
        the count tables (int64 keys) and each edge's reward moments (float64)."""
        meta = {"n_states": self.n_states, "n_actions": self.n_actions, "seed": self.seed,
                "config": self.config.model_dump(mode="json", exclude={"kind"}), "n_transitions": self.n_transitions}  # fmt: skip
        write_arrays(path, FORMAT_NAME, FORMAT_VERSION, meta, self._arrays())

    @classmethod
    def load(cls, path: Path) -> CountsPredictor:
        path = Path(path)

        def bad(problem: str) -> FileFormatError:
            return FileFormatError(f"{path}: not a readable counts predictor file: {problem}")

        meta, arrays = read_arrays(path, FORMAT_NAME, FORMAT_VERSION, older={b"MLCOUNTS": "version 1"})
        try:
            config = cls.Config.model_validate(meta["config"])
            pred = cls(config, n_states=int(meta["n_states"]), n_actions=int(meta["n_actions"]), seed=int(meta["seed"]))
        except Exception as exc:  # noqa: BLE001 -- any inconsistency of a file that passed the checksum
            raise bad(f"inconsistent contents ({exc})") from None
        pred._restore(arrays, meta, bad)
        return pred

    def _restore(self, arrays: dict[str, np.ndarray], meta: dict, bad) -> None:
        names = {"log_s", "log_a", "log_s2", "log_r", "log_term", "rkey", "rn", "ekey", "ecount", "ersum", "rsum",
                 "rsum2"}  # fmt: skip
        if set(arrays) != names:
            raise bad(f"arrays {sorted(arrays)} are not {sorted(names)}")
        if any(arr.ndim != 1 for arr in arrays.values()):
            raise bad("an array is not one-dimensional")
        n = len(arrays["log_s"])
        if n != int(meta.get("n_transitions", -1)) or any(len(arrays[k]) != n for k in names if k.startswith("log_")):
            raise bad("the experience log's columns disagree in length")
        for k in ("rkey", "rn", "ekey", "ecount"):
            if arrays[k].dtype != np.int64:
                raise bad(f"array '{k}' is {arrays[k].dtype}, not int64")
        for k in ("ersum", "rsum", "rsum2"):
            if arrays[k].dtype != np.float64:
                raise bad(f"array '{k}' is {arrays[k].dtype}, not float64")
        for k in ("log_s", "log_a", "log_s2", "log_r", "log_term"):
            if arrays[k].dtype != self._log.dtypes[k[4:]]:
                raise bad(f"array '{k}' is {arrays[k].dtype}, not {np.dtype(self._log.dtypes[k[4:]])}")
        rkey, rn, ekey, ecount, ersum = (arrays[k] for k in ("rkey", "rn", "ekey", "ecount", "ersum"))
        S, A = self.n_states, self.n_actions
        if len(rn) != len(rkey) or any(len(arrays[k]) != len(ekey) for k in ("ecount", "ersum", "rsum", "rsum2")):
            raise bad("count tables disagree in length")
        if np.any(np.diff(rkey) <= 0) or np.any(np.diff(ekey) <= 0):
            raise bad("count tables are not sorted")
        if len(rkey) and (rkey[0] < 0 or rkey[-1] >= S * A):
            raise bad("a (state, action) key is out of range")
        if np.any(ecount <= 0) or np.any(rn <= 0):
            raise bad("a count is not positive")
        erow = ekey // (2 * S)
        if not np.array_equal(np.unique(erow), rkey):
            raise bad("edge and pair tables name different (state, action) pairs")
        sums = np.bincount(np.searchsorted(rkey, erow), weights=ecount, minlength=len(rkey))
        if not np.array_equal(sums.astype(np.int64), rn) or int(rn.sum()) != n:
            raise bad("pair counts are not the sums of their edge counts and the log's length")
        # the log's edges, in int64: (s*A+a)*S+s' passes 2**31 at the paper's size
        log_s, log_a, log_s2 = (arrays[k].astype(np.int64) for k in ("log_s", "log_a", "log_s2"))
        log_key = ((log_s * A + log_a) * S + log_s2) * 2 + arrays["log_term"].astype(np.int64)
        uk, counts = np.unique(log_key, return_counts=True)
        if not (np.array_equal(uk, ekey) and np.array_equal(counts, ecount)):
            raise bad("the edge counts are not those of the experience log")
        self._log.append(
            s=arrays["log_s"], a=arrays["log_a"], s2=arrays["log_s2"], r=arrays["log_r"], term=arrays["log_term"]
        )
        once = np.searchsorted(rkey, erow[ecount == 1])  # outcomes seen exactly once, per pair
        self._pairs = np.stack((rkey, rn, np.bincount(once, minlength=len(rkey)).astype(np.int64)))
        self._edges = np.stack((ekey, ecount))
        self._sums = np.stack((ersum, arrays["rsum"], arrays["rsum2"]))
        self._edge_model = _kernels().model(self._pairs, self._edges, self._sums, S)
