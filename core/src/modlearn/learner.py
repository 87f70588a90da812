"""The multi-module learner (paper section 3, Fig. 1).

A module is a predictor (forward model) and a planner. At each step every module scores the
transition just observed, the gate selects one module, the transition is stored for that module,
and the selected module's policy acts. When the gate says every module predicts badly, a module is
added and fed the sensory-motor data for a while (section 3.4). Models are updated and re-planned
at the end of each trial.

Two options go beyond the paper (both off by default): an *opening* (``agent.opening``) holds one
action at a trial's start until the state changes, so that the gate has seen the other agent move
before any module acts; and trials that put their module in doubt (:meth:`Gate.in_doubt`) can be
held out of its model (``agent.new_module.hold_doubtful``) until a trial decides, so that the first
trials of a new situation neither teach the old module nor stop surprising it.
"""

from __future__ import annotations

import json
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from modlearn.interfaces import Gate, GateInput, Planner, Predictor, Transition, renumber
from modlearn.io import atomic_write, file_sha256, read_arrays, write_arrays
from modlearn.merging import agreement
from modlearn.registry import Registry

if TYPE_CHECKING:
    from modlearn.config import AgentConfig

#: agent.json's format name and version (1: before the per-file digests and the array container;
#: 2: each planner wrote its own file, before :meth:`Planner.state_dict`).
CHECKPOINT_FORMAT = "modlearn-agent"
CHECKPOINT_VERSION = 3
AGENT_FILE = "agent.json"
#: A module's planner file: a :func:`modlearn.io.write_arrays` container of the planner's
#: :meth:`~modlearn.interfaces.Planner.state_dict`, its kind and size in the metadata.
PLANNER_FILE_FORMAT = "modlearn-planner-state"
PLANNER_FILE_VERSION = 1


@dataclass
class Module:
    """One predictor + planner pair and the transitions it was given in the current trial."""

    predictor: Predictor
    planner: Planner
    pending: list[Transition] = field(default_factory=list)
    held: list[list[Transition]] = field(default_factory=list)  # trials in doubt
    steps_selected: int = 0
    seconds: dict[str, float] = field(default_factory=lambda: {"update": 0.0, "plan": 0.0})

    def flush(self) -> bool:
        """Store the pending transitions in the model and re-plan (eq. 1-3); True if any."""
        if not self.pending:
            return False
        t0 = time.perf_counter()
        s, a, s2, r, t = zip(*self.pending, strict=True)
        self.predictor.update(np.array(s, np.int64), np.array(a, np.int64), np.array(s2, np.int64),
                              np.array(r, np.float64), np.array(t, bool))  # fmt: skip
        self.pending.clear()
        model = self.predictor.planning_model()
        t1 = time.perf_counter()
        self.planner.plan(model)
        self.seconds["update"] += t1 - t0
        self.seconds["plan"] += time.perf_counter() - t1
        return True

    def replan(self) -> None:
        """Re-plan on the model as it is (eq. 3), the pending transitions not in it yet."""
        t0 = time.perf_counter()
        self.planner.plan(self.predictor.planning_model())
        self.seconds["plan"] += time.perf_counter() - t0


class StepResult(NamedTuple):
    """What :meth:`ModularAgent.observe` gives for one step (a named tuple: built every step)."""

    selected: int  #: the module that stores the step and acts next
    added_module: bool  #: a module was added at this step
    all_bad: bool  #: the gate found every module wrong (section 3.4)
    #: the gate's per-module gating signal (:attr:`GateDecision.signal`: log g_i for the ``fit``
    #: and ``paper`` gates), a float64 array of shape (n,), n the modules the gate decided among
    #: (at the step a module is added, the modules before it); a copy, the caller may keep it
    signal: np.ndarray


_MASK32 = 0xFFFFFFFF


def _hash_constants(init: int, mult: int, n: int) -> list[int]:
    out = [init]
    for _ in range(n):
        out.append(out[-1] * mult & _MASK32)
    return out


#: numpy's SeedSequence hash constants (numpy/random/bit_generator.pyx: INIT_A, MULT_A for the
#: entropy pool, INIT_B, MULT_B for the output), as the sequence each hash step uses
_HASH_A = _hash_constants(0x43B0D7E5, 0x931E8875, 64)
_HASH_B = _hash_constants(0x8B51F9DD, 0x58F38DED, 2)
_MIX_L, _MIX_R = 0xCA01F9DD, 0x4973F715


def derive_seed(*parts: int) -> int:
    """A 63-bit seed from integers (stable across runs and platforms): the first 64-bit word of
    ``numpy.random.SeedSequence(parts).generate_state(2, np.uint64)``, shifted right by one.

    Computed here in Python integers, word for word as numpy's SeedSequence does it (a pool of
    four 32-bit words, mixed by its hash), which costs a tenth of building the SeedSequence; the
    learner asks for a seed per module and trial. ``tests`` compare it with numpy's."""
    words = []  # each part as 32-bit words, least significant first (numpy's _int_to_uint32_array)
    for part in parts:
        n = int(part)
        if n < 0:
            raise ValueError(f"derive_seed: {n} is negative (a seed is made of non-negative integers)")
        words.append(n & _MASK32)
        n >>= 32
        while n:
            words.append(n & _MASK32)
            n >>= 32
    M = _MASK32
    H = _HASH_A if 16 + 4 * len(words) < len(_HASH_A) else _hash_constants(_HASH_A[0], 0x931E8875, 17 + 4 * len(words))
    # mix_entropy: hash each word into the pool, then every pool word into every other one, then
    # the words beyond the pool's four into each pool word; hashmix(v) = ((v ^ h_k) * h_k+1) ^ >> 16
    pool = []
    for k in range(4):
        v = ((words[k] if k < len(words) else 0) ^ H[k]) * H[k + 1] & M
        pool.append(v ^ v >> 16)
    k = 4
    for src in range(4):
        for dst in range(4):
            if src != dst:
                v = (pool[src] ^ H[k]) * H[k + 1] & M
                k += 1
                mixed = (_MIX_L * pool[dst] - _MIX_R * (v ^ v >> 16)) & M
                pool[dst] = mixed ^ mixed >> 16
    for w in words[4:]:
        for dst in range(4):
            v = (w ^ H[k]) * H[k + 1] & M
            k += 1
            mixed = (_MIX_L * pool[dst] - _MIX_R * (v ^ v >> 16)) & M
            pool[dst] = mixed ^ mixed >> 16
    # generate_state: the first two 32-bit output words make the 64-bit word (little-endian)
    B = _HASH_B
    lo = (pool[0] ^ B[0]) * B[1] & M
    hi = (pool[1] ^ B[1]) * B[2] & M
    return ((lo ^ lo >> 16) | (hi ^ hi >> 16) << 32) >> 1


class ModularAgent:
    """The learning agent: a list of modules and a gate.

    ``cfg`` is the validated ``agent`` section of an experiment config.
    """

    def __init__(self, cfg: AgentConfig, registry: Registry, *, n_states: int, n_actions: int, seed: int,
                 state_shape: tuple[int, ...] | None = None) -> None:  # fmt: skip
        self.cfg = cfg
        self.registry = registry
        self.n_states, self.n_actions, self.seed = n_states, n_actions, seed
        self.state_shape = (int(n_states),) if state_shape is None else tuple(int(n) for n in state_shape)
        if cfg.opening.action is not None and not cfg.opening.action < n_actions:
            raise ValueError(f"agent.opening.action: {cfg.opening.action} is not an action of this environment "
                             f"(range({n_actions}))")  # fmt: skip
        self.gate: Gate = registry.build(cfg.gate, "gate", seed=seed)
        self.modules: list[Module] = []
        self.active = 0
        self.feed_left = 0  # steps the newest module still acts and learns alone
        self.feed_trials_left = 0  # whole trials it still does
        self._feed_trial = False
        self.learning = True
        # (module, index in its pending) of the last steps: what goes to a new module (section 3.4)
        self._window: deque[tuple[int, int]] = deque(maxlen=cfg.new_module.window)
        self._trial = 0
        self._added_in_trial = False
        self.opening_left = 0  # steps of the trial's opening still to come
        #: the merges of the last :meth:`end_trial`, as (index, into) (agent.merge)
        self.merged: list[tuple[int, int]] = []
        self.add_module()
        if cfg.merge.enabled:
            if type(self.gate).remove_module is Gate.remove_module:
                raise ValueError(f"agent.merge: gate {cfg.gate.kind!r} cannot merge modules (it does not implement "
                                 "Gate.remove_module)")  # fmt: skip
            if self.modules[0].predictor.experience() is None:
                raise ValueError(f"agent.merge: predictor {cfg.predictor.kind!r} keeps no transitions "
                                 "(Predictor.experience), so its modules cannot be merged")  # fmt: skip

    # --- modules -----------------------------------------------------------------------------

    def _build_module(self, index: int) -> Module:
        ctx = {"n_states": self.n_states, "n_actions": self.n_actions}
        predictor = self.registry.build(self.cfg.predictor, "predictor", seed=derive_seed(self.seed, index, 1),
                                        state_shape=self.state_shape, **ctx)  # fmt: skip
        planner = self.registry.build(self.cfg.planner, "planner", seed=derive_seed(self.seed, index, 2), **ctx)
        return Module(predictor, planner)

    def add_module(self) -> int:
        self.modules.append(self._build_module(len(self.modules)))
        self.gate.add_module()
        op = self.cfg.opening
        if op.action is not None and self.n_modules == op.min_modules:
            # from the next trial on every trial begins with the opening: what a module's planner
            # observed of the old way of acting (the returns that followed its pairs when the
            # module acted from the start) no longer says what follows them (cf. young again)
            for m in self.modules[:-1]:
                m.planner.behaviour_changed()
                m.replan()
        return len(self.modules) - 1

    @property
    def n_modules(self) -> int:
        return len(self.modules)

    # --- the step loop -----------------------------------------------------------------------

    def freeze(self) -> None:
        """Stop learning (evaluation, deployment): no experience is stored, no module added, and
        a new module's feeding ends; the gate still selects."""
        self.learning = False
        self.feed_left = 0

    def begin_trial(self, trial: int, opponent: str | None = None) -> None:
        """A trial starts; ``opponent`` is the ground truth for the gate's :meth:`Gate.observe_truth`
        (used by the oracle baselines only). Each planner's generator restarts from (seed, trial,
        module), so a resumed run acts exactly like an uninterrupted one."""
        self._trial = trial
        self.gate.begin_trial()
        self.gate.observe_truth(opponent)
        self._window.clear()
        self._added_in_trial = False
        op = self.cfg.opening
        self.opening_left = op.max_steps if op.action is not None and self.n_modules >= op.min_modules else 0
        for i, m in enumerate(self.modules):
            m.planner.reseed(derive_seed(self.seed, trial, i, 3))
            m.planner.begin_trial()
        self._feed_trial = self.feed_trials_left > 0 and self.learning
        if self._feed_trial:
            self.feed_trials_left -= 1
        self.active = self.n_modules - 1 if self._feeding else self.gate.current()

    @property
    def _feeding(self) -> bool:
        """The newest module acts and learns alone (section 3.4: fed "for a while")."""
        return self.feed_left > 0 or self._feed_trial

    def act(self, state: int, *, explore: bool = True) -> int:
        """The action for ``state``: the selected module's planner's (``explore``: with its
        exploration); in the trial's opening, the opening action."""
        if self.opening_left > 0:
            return int(self.cfg.opening.action)
        return self.modules[self.active].planner.act(int(state), explore=explore)

    def _score(self, t: Transition) -> GateInput:
        """Every module's view of the transition: one :meth:`Predictor.score` call per module."""
        scores: list[float] = []
        for m in self.modules:
            scores.extend(m.predictor.score(t))
        # one float64 array, a row per module; the fields are its columns, given in GateInput's
        # order (transition, prob, visits, novelty, stay_prob): positionally, a third cheaper
        fields = np.array(scores, dtype=float).reshape(-1, 4)
        return GateInput(t, fields[:, 0], fields[:, 1], fields[:, 2], fields[:, 3])

    def observe(self, state: int, action: int, next_state: int, reward: float, terminal: bool) -> StepResult:
        """Score the transition under every module, let the gate choose, store the experience."""
        t = Transition(int(state), int(action), int(next_state), float(reward), bool(terminal))
        observation = self._score(t)
        if self.opening_left > 0:
            self.opening_left = 0 if next_state != state or terminal else self.opening_left - 1
        decision = self.gate.step(observation)
        added = False
        if self._feeding:
            selected = self.n_modules - 1
            self.feed_left = max(0, self.feed_left - 1)
        else:
            selected = decision.selected
            nm = self.cfg.new_module
            if decision.all_bad and self.learning and nm.enabled and self.n_modules < self.cfg.max_modules:
                selected = self.add_module()
                self.feed_left = nm.feed_steps
                self.feed_trials_left = nm.feed_trials
                added = self._added_in_trial = True
                self._hand_over_held(selected)
                self._hand_over_window(selected)
        module = self.modules[selected]
        if self.learning:
            module.pending.append(t)
            module.planner.observe(t)
        self._window.append((selected, len(module.pending) - 1))
        module.steps_selected += 1
        self.active = selected
        return StepResult(selected, added, decision.all_bad, np.array(decision.signal, dtype=float))

    def _hand_over_window(self, new: int) -> None:
        """The transitions that showed every module was wrong go to the new module (section 3.4)."""
        if not self.learning:
            return
        moved: dict[int, list[int]] = {}
        for owner, idx in self._window:
            if owner != new and idx >= 0:
                moved.setdefault(owner, []).append(idx)
        for owner, idxs in moved.items():
            pend = self.modules[owner].pending
            for idx in sorted(set(idxs), reverse=True):
                if idx < len(pend):
                    self.modules[new].pending.insert(0, pend.pop(idx))
        self._window.clear()

    def _hand_over_held(self, new: int) -> None:
        """Trials held back in doubt were the new situation's first: they go to the new module."""
        for i, m in enumerate(self.modules):
            if i != new and m.held:
                self.modules[new].pending[:0] = [t for trial in reversed(m.held) for t in trial]
                m.held = []

    def end_trial(self) -> list[int]:
        """Update each module that got experience and re-plan; return their indices.

        With ``assign_experience: trial`` the trial's transitions first all go to the module the
        gate selects at its end (not in a trial in which a module was added or fed). With
        ``new_module.hold_doubtful`` = k, a module the trial put in doubt (:meth:`Gate.in_doubt`)
        keeps it back, with up to k - 1 doubtful trials before it; a trial that looks right lets the
        held ones in."""
        regular = self.learning and not self._feeding and not self._added_in_trial
        if self.cfg.assign_experience == "trial" and regular:
            owner = self.modules[self.gate.current()]
            for m in self.modules:
                if m is not owner and m.pending:
                    owner.pending.extend(m.pending)
                    m.pending.clear()
        nm = self.cfg.new_module
        keep = nm.hold_doubtful if nm.enabled and self.n_modules < self.cfg.max_modules else 0
        doubt = self.gate.in_doubt() if keep and regular else None
        for i, m in enumerate(self.modules if self.learning else ()):
            if doubt is not None and i < len(doubt) and doubt[i] and m.pending:
                m.held.append(m.pending)
                m.pending = []
                while len(m.held) > keep:
                    m.pending.extend(m.held.pop(0))
            else:
                m.pending[:0] = [t for trial in m.held for t in trial]
                m.held = []
        updated = [i for i, m in enumerate(self.modules) if m.flush()]
        self.merged = []
        if self.cfg.merge.enabled and self.learning and not self._feeding:
            pair = self._duplicates()
            if pair is not None:
                self.merge_modules(*pair)
                self.merged = [pair]
                updated = sorted({i - (i > pair[0]) for i in updated if i != pair[0]} | {pair[1]})
        return updated

    def _duplicates(self) -> tuple[int, int] | None:
        """The two modules that agree best (:func:`modlearn.merging.agreement`), as (younger,
        older), if any two agree (``agent.merge``)."""
        c = self.cfg.merge
        exps = [m.predictor.experience() for m in self.modules]
        best: tuple[float, int, int] | None = None
        for j in range(1, self.n_modules):
            for i in range(j):
                ag = agreement(exps[i], exps[j], n_states=self.n_states, n_actions=self.n_actions,
                               min_visits=c.min_visits)  # fmt: skip
                if ag.shared_transitions >= c.min_shared and ag.p_value >= c.p_value:
                    if best is None or ag.p_value > best[0]:
                        best = (ag.p_value, j, i)
        return None if best is None else (best[1], best[2])

    def merge_modules(self, index: int, into: int) -> None:
        """Module ``index``'s experience goes into module ``into``'s model (as if it had been
        observed there: for counts, the counts add), ``into`` re-plans, the gate's state follows
        (:meth:`Gate.remove_module`) and module ``index`` goes; the modules after it move down by
        one. Between trials only."""
        if any(m.pending for m in self.modules):
            raise RuntimeError("merge_modules() between trials only: a module has pending transitions")
        keep, gone = self.modules[into], self.modules[index]
        self.gate.remove_module(index, into)
        exp = gone.predictor.experience()
        assert exp is not None
        t0 = time.perf_counter()
        keep.predictor.update(exp["s"], exp["a"], exp["s2"], exp["r"], exp["term"])
        model = keep.predictor.planning_model()
        t1 = time.perf_counter()
        keep.planner.plan(model)
        keep.seconds["update"] += gone.seconds["update"] + t1 - t0
        keep.seconds["plan"] += gone.seconds["plan"] + time.perf_counter() - t1
        keep.steps_selected += gone.steps_selected
        keep.held.extend(gone.held)
        del self.modules[index]
        self.active = renumber(self.active, index, into)

    # --- checkpoints -------------------------------------------------------------------------

    def save(self, folder: Path) -> None:
        """Write the agent into ``folder`` (which must exist and be empty), between trials: each
        module's predictor file and, when its planner keeps a state (:meth:`Planner.state_dict`),
        its planner file; then ``agent.json`` (written atomically) with the counters, the gate's
        state and the SHA-256 of every module file, so that a file changed or swapped between
        modules is found at :meth:`load`."""
        folder = Path(folder)
        files: dict[str, str] = {}
        for i, m in enumerate(self.modules):
            if m.pending:
                raise RuntimeError("save() between trials only: module has pending transitions")
            m.predictor.save(folder / f"module{i}.predictor")
            files[f"module{i}.predictor"] = file_sha256(folder / f"module{i}.predictor")
            planner_state = m.planner.state_dict()
            if planner_state is not None:  # its values: a loaded agent acts as it did
                meta = {"kind": self.cfg.planner.kind, "n_states": self.n_states, "n_actions": self.n_actions}
                write_arrays(folder / f"module{i}.planner", PLANNER_FILE_FORMAT, PLANNER_FILE_VERSION, meta,
                             planner_state)  # fmt: skip
                files[f"module{i}.planner"] = file_sha256(folder / f"module{i}.planner")
        state = {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "n_states": self.n_states,
            "n_actions": self.n_actions,
            "seed": self.seed,
            "n_modules": self.n_modules,
            "feed_left": self.feed_left,
            "feed_trials_left": self.feed_trials_left,
            "active": self.active,
            "steps_selected": [m.steps_selected for m in self.modules],
            "held": [[[list(t) for t in trial] for trial in m.held] for m in self.modules],
            "predictor_kind": self.cfg.predictor.kind,
            "planner_kind": self.cfg.planner.kind,
            "gate_kind": self.cfg.gate.kind,
            "gate": self.gate.state_dict(),
            "files": files,
        }
        with atomic_write(folder / AGENT_FILE) as fh:
            fh.write(json.dumps(state, indent=1).encode())

    def load(self, folder: Path) -> None:
        """Restore what :meth:`save` wrote (the agent must be built from the same config).

        Everything is read and checked first -- agent.json field by field and against the config,
        each module file against its SHA-256 and its contents, the gate's state -- and only then
        put in place: on any problem a ``ValueError`` names the file and the field, and the
        agent is left as it was."""
        folder = Path(folder)
        path = folder / AGENT_FILE
        try:
            state = json.loads(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ValueError(f"{path}: cannot read ({exc.strerror or exc})") from None
        except (ValueError, UnicodeDecodeError) as exc:
            raise ValueError(f"{path}: not a JSON file (truncated or damaged: {exc})") from None
        if not isinstance(state, dict):
            raise ValueError(f"{path}: not a modlearn agent checkpoint (not a mapping)")
        if state.get("format") != CHECKPOINT_FORMAT or state.get("version") != CHECKPOINT_VERSION:
            raise ValueError(f"{path}: format {state.get('format')!r} version {state.get('version')!r}; this "
                             f"modlearn reads {CHECKPOINT_FORMAT!r} version {CHECKPOINT_VERSION} only (a checkpoint "
                             "of an older modlearn cannot be resumed)")  # fmt: skip

        def bad(key: str, problem: str) -> ValueError:
            return ValueError(f"{path}: {key}: {problem}")

        def count(key: str, lo: int = 0, hi: int | None = None) -> int:
            v = state.get(key)
            if not isinstance(v, int) or isinstance(v, bool) or v < lo or (hi is not None and v > hi):
                rng = f"an integer >= {lo}" if hi is None else f"an integer in {lo}..{hi}"
                raise bad(key, f"{v!r} is not {rng}")
            return v

        for key, want in (("predictor_kind", self.cfg.predictor.kind), ("planner_kind", self.cfg.planner.kind),
                          ("gate_kind", self.cfg.gate.kind), ("n_states", self.n_states),
                          ("n_actions", self.n_actions), ("seed", self.seed)):  # fmt: skip
            if state.get(key) != want:
                raise bad(key, f"{state.get(key)!r}, but the run's config and environment give {want!r}")
        n = count("n_modules", 1, self.cfg.max_modules)
        gate_state, steps, held_state, files = (state.get(k) for k in ("gate", "steps_selected", "held", "files"))
        seen = {"gate.n_modules": gate_state.get("n_modules") if isinstance(gate_state, dict) else None,
                "steps_selected": len(steps) if isinstance(steps, list) else None,
                "held": len(held_state) if isinstance(held_state, list) else None,
                "files": sum(f"module{i}.predictor" in files for i in range(len(files)))
                if isinstance(files, dict) else None}  # fmt: skip
        if any(v is not None and v != n for v in seen.values()):
            raise bad("n_modules", f"{n}, but " + ", ".join(f"{k} has {v}" for k, v in seen.items() if v is not None)
                      + " (the fields disagree)")  # fmt: skip
        active = count("active", 0, n - 1)
        feed_left, feed_trials_left = count("feed_left"), count("feed_trials_left")
        if not isinstance(steps, list) or len(steps) != n or any(
            not isinstance(x, int) or isinstance(x, bool) or x < 0 for x in steps
        ):  # fmt: skip
            raise bad("steps_selected", f"expected {n} step counts, got {str(steps)[:80]}")
        held = self._read_held(held_state, n, bad)
        if not isinstance(gate_state, dict) or gate_state.get("n_modules", n) != n:
            got = gate_state.get("n_modules") if isinstance(gate_state, dict) else gate_state
            raise bad("gate.n_modules", f"{got!r} disagrees with n_modules {n}")
        if not isinstance(files, dict) or not all(isinstance(v, str) for v in files.values()):
            raise bad("files", "expected a mapping of module file names to SHA-256 digests")
        expected = {f"module{i}.predictor" for i in range(n)}
        if not expected <= set(files) or set(files) - expected - {f"module{i}.planner" for i in range(n)}:
            raise bad("files", f"names {sorted(files)}, not the files of {n} modules")
        for name, digest in files.items():
            if not (folder / name).is_file():
                raise ValueError(f"{folder / name}: missing (agent.json lists it)")
            if file_sha256(folder / name) != digest:
                raise ValueError(f"{folder / name}: its SHA-256 is not agent.json's files.{name} (the file was "
                                 "changed, damaged or swapped with another)")  # fmt: skip
        # every file is what was written: now read them into new modules and a new gate
        pred_cls = type(self.modules[0].predictor)
        modules = []
        for i in range(n):
            m = self._build_module(i)
            ppath = folder / f"module{i}.predictor"
            predictor = pred_cls.load(ppath)
            for attr in ("n_states", "n_actions", "seed", "config"):
                mine, theirs = getattr(m.predictor, attr, None), getattr(predictor, attr, None)
                if attr == "config":
                    mine, theirs = (c.model_dump(mode="json", exclude={"kind"}) for c in (mine, theirs))
                if mine != theirs:
                    raise ValueError(f"{ppath}: its {attr} is not module {i}'s of this run (a file of another "
                                     "module or run)")  # fmt: skip
            m.predictor = predictor
            m.steps_selected, m.held = steps[i], held[i]
            if f"module{i}.planner" in files:
                self._load_planner(m.planner, folder / f"module{i}.planner")
            elif m.predictor.n_transitions:
                m.planner.plan(m.predictor.planning_model())
            modules.append(m)
        gate: Gate = self.registry.build(self.cfg.gate, "gate", seed=self.seed)
        for _ in range(n):
            gate.add_module()
        try:
            gate.load_state_dict(gate_state)
        except ValueError as exc:  # the built-in gates' messages start with the field
            field_, _, problem = str(exc).partition(": ")
            raise (bad(f"gate.{field_}", problem) if problem else bad("gate", str(exc))) from None
        except (KeyError, TypeError, IndexError) as exc:  # a plugin gate's load_state_dict that does not check
            raise bad("gate", f"the gate cannot restore this state ({type(exc).__name__}: {exc})") from None
        selected = gate.current()
        if not 0 <= selected < n:
            raise bad("gate.selected", f"{selected} is not a module index (n_modules {n})")
        self.modules, self.gate, self.active = modules, gate, active
        self.feed_left, self.feed_trials_left = feed_left, feed_trials_left

    def _load_planner(self, planner: Planner, path: Path) -> None:
        """Restore ``planner`` from the planner file at ``path``; a ``ValueError`` names the file."""
        meta, state = read_arrays(path, PLANNER_FILE_FORMAT, PLANNER_FILE_VERSION)
        want = {"kind": self.cfg.planner.kind, "n_states": self.n_states, "n_actions": self.n_actions}
        for key, value in want.items():
            if meta.get(key) != value:
                raise ValueError(f"{path}: {key}: {meta.get(key)!r}, but this run's planner has {value!r}")
        try:
            planner.load_state_dict(state)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
        except (KeyError, TypeError, IndexError) as exc:  # a plugin planner's load_state_dict that does not check
            raise ValueError(f"{path}: the planner cannot restore this state ({type(exc).__name__}: {exc})") from None

    def _read_held(self, held: Any, n: int, bad: Any) -> list[list[list[Transition]]]:
        """agent.json's held trials per module, checked: transitions of this environment."""
        S, A = self.n_states, self.n_actions
        if not isinstance(held, list) or len(held) != n:
            raise bad("held", f"expected the held trials of {n} modules")
        out = []
        for i, trials in enumerate(held):
            if not isinstance(trials, list):
                raise bad(f"held.{i}", "expected a list of trials")
            mod = []
            for j, trial in enumerate(trials):
                rows = []
                for t in trial if isinstance(trial, list) else [None]:
                    ok = isinstance(t, list) and len(t) == 5
                    if ok:
                        s, a, s2, r, term = t
                        ok = (all(isinstance(x, int) and not isinstance(x, bool) for x in (s, a, s2))
                              and 0 <= s < S and 0 <= a < A and 0 <= s2 < S and isinstance(term, bool)
                              and isinstance(r, int | float) and not isinstance(r, bool))  # fmt: skip
                    if not ok:
                        raise bad(f"held.{i}.{j}", f"{str(t)[:60]} is not a transition (s, a, s', r, terminal)")
                    rows.append(Transition(int(s), int(a), int(s2), float(r), bool(term)))
                mod.append(rows)
            out.append(mod)
        return out
