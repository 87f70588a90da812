"""Environment kind ``gymnasium``: the contract kit on real gymnasium environments, the outcomes,
the contexts, the shifted Discrete spaces and the messages of a bad config."""

from __future__ import annotations

import re
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from modlearn import Outcome
from modlearn.config import ConfigError, experiment_model, read_yaml, validate_model
from modlearn.plugins import load_plugins
from modlearn.testing import check_environment
from modlearn_env_gymnasium import GymnasiumEnv, GymnasiumEnvConfig
from pydantic import ValidationError

EXAMPLE = Path(__file__).resolve().parents[3] / "examples" / "gymnasium_contexts.yaml"
WEST = ["FFSFF", "FHFHF", "FFFFF", "FHFHF", "GFFFF"]
EAST = ["FFSFF", "FHFHF", "FFFFF", "FHFHF", "FFFFG"]
LEFT, DOWN, RIGHT, UP = range(4)  # FrozenLake's actions


def corners(**extra) -> GymnasiumEnvConfig:
    return GymnasiumEnvConfig(id="FrozenLake-v1", kwargs={"is_slippery": False},
                              contexts={"west": {"kwargs": {"desc": WEST}}, "east": {"kwargs": {"desc": EAST}}},
                              **extra)  # fmt: skip


def walk(env: GymnasiumEnv, context: str, actions: list[int]) -> list[tuple]:
    env.reset(seed=0, options={"opponent_policy": context})
    return [env.step(a) for a in actions]


def test_the_kit_passes_on_frozenlake_contexts():
    check_environment(lambda: GymnasiumEnv(corners()))


def test_the_kit_passes_on_a_slippery_context_and_a_wrapped_one():
    config = GymnasiumEnvConfig(id="FrozenLake-v1", contexts={
        "slippery": {"kwargs": {"is_slippery": True}},
        "short": {"kwargs": {"is_slippery": False},
                  "wrappers": [{"path": "gymnasium.wrappers:TimeLimit", "kwargs": {"max_episode_steps": 3}}]},
    })  # fmt: skip
    check_environment(lambda: GymnasiumEnv(config))
    env = GymnasiumEnv(config)
    steps = walk(env, "short", [LEFT, LEFT, LEFT])  # into the wall three times: the wrapper's limit
    assert [s[3] for s in steps] == [False, False, True] and steps[-1][4]["outcome"] is Outcome.TIMEOUT


@pytest.mark.parametrize("env_id", ["CliffWalking-v1", "Taxi-v4"])
def test_the_kit_passes_on_other_stock_discrete_tasks(env_id):
    check_environment(lambda: GymnasiumEnv(GymnasiumEnvConfig(id=env_id, max_episode_steps=50)))


def test_each_context_has_its_own_map_and_outcomes():
    env = GymnasiumEnv(corners())
    assert env.opponent_policies == ("west", "east") and (env.n_states, env.n_actions) == (25, 4)
    to_west = [DOWN, DOWN, DOWN, DOWN, LEFT, LEFT]  # (0,2) down column 2, then to (4,0)
    *_, (state, reward, terminated, truncated, info) = walk(env, "west", to_west)
    assert (state, reward, terminated, info["outcome"], info["opponent_policy"]) == (20, 1.0, True, Outcome.SUCCESS, "west")
    steps = walk(env, "east", to_west)  # the same walk in the other context: the corner is ice
    assert steps[-1][0] == 20 and not any(s[2] or s[3] for s in steps)
    assert all(s[4]["outcome"] is Outcome.NONE and s[4]["opponent_policy"] == "east" for s in steps)
    *_, (state, reward, terminated, _, info) = walk(env, "east", [DOWN, DOWN, DOWN, DOWN, RIGHT, RIGHT])
    assert (state, reward, terminated, info["outcome"]) == (24, 1.0, True, Outcome.SUCCESS)
    *_, (state, reward, terminated, _, info) = walk(env, "west", [LEFT, DOWN])  # (0,1) then the hole (1,1)
    assert (state, reward, terminated, info["outcome"]) == (6, 0.0, True, Outcome.FAILURE)


def test_shared_wrappers_come_first_and_state_shape_is_given_to_predictors():
    config = GymnasiumEnvConfig(id="FrozenLake-v1", kwargs={"is_slippery": False}, state_shape=(4, 4),
                                wrappers=[{"path": "gymnasium.wrappers:TimeLimit", "kwargs": {"max_episode_steps": 3}}],
                                contexts={"a": {"wrappers": ["gymnasium.wrappers.RecordEpisodeStatistics"]}})  # fmt: skip
    env = GymnasiumEnv(config)
    assert env.state_shape == (4, 4) and GymnasiumEnv(corners()).state_shape == (25,)
    inner = env._envs["a"]
    assert type(inner).__name__ == "RecordEpisodeStatistics" and type(inner.env).__name__ == "TimeLimit"
    assert [s[3] for s in walk(env, "a", [LEFT] * 3)] == [False, False, True]
    with pytest.raises(ValueError, match=r"^environment.state_shape: \[4, 5\] has 20 cells, but FrozenLake-v1 has 25"):
        GymnasiumEnv(corners(state_shape=(4, 5)))
    with pytest.raises(ValueError, match=r"^environment.wrappers.0: gymnasium.wrappers:TimeLimit failed: TypeError"):
        GymnasiumEnv(corners(wrappers=[{"path": "gymnasium.wrappers:TimeLimit", "kwargs": {"steps": 3}}]))


def test_no_contexts_is_one_called_default():
    env = GymnasiumEnv(GymnasiumEnvConfig(id="FrozenLake-v1"))
    assert env.opponent_policies == ("default",) and env.reset(seed=0)[1]["opponent_policy"] == "default"


def test_a_reset_without_a_context_keeps_the_last_one():
    env = GymnasiumEnv(corners())
    assert env.reset(seed=0)[1]["opponent_policy"] == "west"
    env.reset(seed=0, options={"opponent_policy": "east"})
    assert env.reset()[1]["opponent_policy"] == "east"


def test_success_reward_decides_what_a_terminated_trial_was():
    env = GymnasiumEnv(corners(success_reward=2.0))  # FrozenLake's goal pays 1: no success
    *_, last = walk(env, "west", [DOWN, DOWN, DOWN, DOWN, LEFT, LEFT])
    assert last[2] and last[4]["outcome"] is Outcome.FAILURE


def test_the_step_limit_is_a_timeout():
    env = GymnasiumEnv(corners(max_episode_steps=4))
    steps = walk(env, "west", [UP] * 4)  # into the top wall
    assert [s[3] for s in steps] == [False, False, False, True] and steps[-1][4]["outcome"] is Outcome.TIMEOUT


class Shifted(gymnasium.Env):
    """A chain whose Discrete spaces start at ``start`` (observation) and ``act_start`` (action):
    action ``act_start + 1`` moves ahead, anything else stays; the last cell is the goal."""

    def __init__(self, n: int = 3, start: int = 0, act_start: int = 0) -> None:
        self.observation_space = gymnasium.spaces.Discrete(n, start=start)
        self.action_space = gymnasium.spaces.Discrete(2, start=act_start)
        self.n, self.start, self.act_start = n, start, act_start

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = 0
        return self.start + self.pos, {}

    def step(self, action):
        assert self.action_space.contains(action)
        self.pos += int(action) == self.act_start + 1
        done = self.pos == self.n - 1
        return self.start + self.pos, float(done), done, False, {}


gymnasium.register("modlearn-test/Shifted-v0", entry_point=Shifted, max_episode_steps=20)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 6), start=st.integers(-5, 5), act_start=st.integers(-3, 3))
def test_states_and_actions_count_from_zero_whatever_the_spaces_start(n, start, act_start):
    config = GymnasiumEnvConfig(id="modlearn-test/Shifted-v0", kwargs={"n": n, "start": start, "act_start": act_start})
    check_environment(lambda: GymnasiumEnv(config), max_steps=200)
    env = GymnasiumEnv(config)
    assert (env.n_states, env.n_actions) == (n, 2) and env.reset(seed=0)[0] == 0
    states = [env.step(1)[0] for _ in range(n - 1)]  # action 1 is the inner act_start + 1: ahead
    assert states == list(range(1, n))


@settings(max_examples=40, deadline=None)
@given(names=st.lists(st.text(min_size=0, max_size=8), min_size=0, max_size=4, unique=True))  # {} too
def test_context_names_are_checked(names):
    contexts = {name: {} for name in names}
    bad = not names or any(not n.strip() or n == "random" for n in names)
    if bad:
        with pytest.raises(ValidationError) as info:
            GymnasiumEnvConfig(id="FrozenLake-v1", contexts=contexts)
        assert info.value.errors()[0]["loc"] == ("contexts",)
    else:
        assert GymnasiumEnvConfig(id="FrozenLake-v1", contexts=contexts).opponent_policies == tuple(names)


@pytest.mark.parametrize(("data", "where", "says"), [
    ({"id": "FrozenLak-v1"}, ("id",), "Did you mean 'FrozenLake-v1'?"),
    ({"id": "no_such_module:Thing-v0"}, ("id",), "cannot import 'no_such_module'"),
    ({"id": "FrozenLake-v1", "contexts": {"a": {"wrappers": ["gymnasium.wrappers:TimeLimt"]}}},
     ("contexts", "a", "wrappers", 0, "path"), "Did you mean 'TimeLimit'?"),
    ({"id": "FrozenLake-v1", "contexts": {"a": {"wrappers": ["TimeLimit"]}}},
     ("contexts", "a", "wrappers", 0, "path"), "is not an import path"),
    ({"id": "FrozenLake-v1", "contexts": {"a": {"kwarg": {}}}}, ("contexts", "a", "kwarg"), "Extra inputs"),
    ({"id": "FrozenLake-v1", "max_episode_steps": 0}, ("max_episode_steps",), "greater than 0"),
    ({"id": "FrozenLake-v1", "state_shape": [5, 0]}, ("state_shape",), "must be positive ints"),
])  # fmt: skip
def test_a_bad_config_names_the_field(data, where, says):
    with pytest.raises(ValidationError) as info:
        GymnasiumEnvConfig(**data)
    err = info.value.errors()[0]
    assert err["loc"] == where and says in err["msg"]


@pytest.mark.parametrize(("data", "says"), [
    ({"id": "Blackjack-v1"}, "environment.contexts.default (Blackjack-v1): its observation space is Tuple("),
    ({"id": "CartPole-v1"}, "environment.contexts.default (CartPole-v1): its observation space is Box of shape (4,), not Discrete"),
    ({"id": "FrozenLake-v1", "contexts": {"small": {}, "big": {"kwargs": {"map_name": "8x8"}}}},
     "environment.contexts.big (FrozenLake-v1): 64 states and 4 actions, but context 'small' has 16 and 4"),
    ({"id": "FrozenLake-v1", "contexts": {"a": {"kwargs": {"map_name": "3x3"}}}},
     "environment.contexts.a (FrozenLake-v1): gymnasium.make with {'map_name': '3x3'} failed: KeyError"),
    ({"id": "FrozenLake-v1", "contexts": {"a": {"wrappers": [{"path": "gymnasium.wrappers:TimeLimit", "kwargs": {"steps": 1}}]}}},
     "environment.contexts.a (FrozenLake-v1).wrappers.0: gymnasium.wrappers:TimeLimit failed: TypeError"),
])  # fmt: skip
def test_a_task_the_kind_cannot_wrap_is_named_when_built(data, says):
    with pytest.raises(ValueError, match="^" + re.escape(says)):
        GymnasiumEnv(GymnasiumEnvConfig(**data))


def test_an_unknown_context_at_reset_names_the_contexts():
    with pytest.raises(ValueError, match="unknown context 'north'.*the contexts: west, east"):
        GymnasiumEnv(corners()).reset(options={"opponent_policy": "north"})


def test_the_example_s_environment_validates_and_a_bad_key_names_its_line():
    registry = load_plugins().registry
    data, root = read_yaml(EXAMPLE)
    cfg = validate_model(experiment_model(registry), data, source=str(EXAMPLE), root=root)
    assert GymnasiumEnv(cfg.environment).opponent_policies == ("west", "east")
    data["environment"]["contexts"]["random"] = data["environment"]["contexts"].pop("east")
    with pytest.raises(ConfigError, match=r"line \d+, environment.contexts: .*'random' cannot name a context"):
        validate_model(experiment_model(registry), data, source=str(EXAMPLE), root=root)


def _schedule_accepts_contexts() -> bool:
    """Whether the core's config check takes the schedule's context names: it reads the config's
    ``opponent_policies`` (GymnasiumEnvConfig has them) where older cores read the class's only."""
    from modlearn.config import validate_config

    data, root = read_yaml(EXAMPLE)
    try:
        validate_config(data, load_plugins().registry, source=str(EXAMPLE), root=root)
    except ConfigError as exc:
        if "has no opponent policy 'west'" in str(exc):
            return False
        raise
    return True


@pytest.mark.skipif(not _schedule_accepts_contexts(), reason="the core's check_schedule reads the environment class's "
                    "opponent_policies, not the config's: the contexts' names are refused (core change needed)")
def test_the_example_trains_and_evaluates_by_context(tmp_path):
    from modlearn import api

    run = api.train(EXAMPLE, run_dir=tmp_path / "run", overrides=["schedule.0.trials=20", "schedule.1.trials=20",
                                                                   "schedule.2.trials=20"])  # fmt: skip
    records = run.metrics
    assert [r["opponent"] for r in records[:40]] == ["west"] * 20 + ["east"] * 20
    assert {r["opponent"] for r in records[40:]} <= {"west", "east"} and len(records) == 60
    assert {r["outcome"] for r in records} <= {"success", "failure", "timeout"}
    result = api.evaluate(run.directory, trials=3)
    assert set(result["policies"]) == {"west", "east"}


def test_module_colon_id_imports_the_module_that_registers_the_env():
    config = GymnasiumEnvConfig(id=f"{__name__}:modlearn-test/Shifted-v0", kwargs={"n": 4})
    assert GymnasiumEnv(config).n_states == 4  # gymnasium.make imports the module too: the README's own-env path
    with pytest.raises(ValidationError, match="no gymnasium environment 'modlearn-test/Nothing-v0' is registered"):
        GymnasiumEnvConfig(id=f"{__name__}:modlearn-test/Nothing-v0")


@settings(max_examples=40, deadline=None)
@given(threshold=st.floats(-1e6, 1e6, allow_nan=False), n=st.integers(2, 5))
def test_a_trial_ending_at_the_goal_is_a_success_exactly_when_its_reward_reaches_the_threshold(threshold, n):
    env = GymnasiumEnv(GymnasiumEnvConfig(id="modlearn-test/Shifted-v0", kwargs={"n": n}, success_reward=threshold))
    env.reset(seed=0)
    steps = [env.step(1) for _ in range(n - 1)]  # the goal pays 1.0
    assert all(s[4]["outcome"] is Outcome.NONE for s in steps[:-1]) and steps[-1][2]
    assert steps[-1][4]["outcome"] is (Outcome.SUCCESS if 1.0 >= threshold else Outcome.FAILURE)


# --- pictures (record_frames, modlearn replay) ---------------------------------------------------


def test_record_frames_passes_a_picture_per_reset_and_step_and_changes_nothing():
    pytest.importorskip("pygame", reason="the toy-text pictures need pygame (the plugin's video extra)")
    cfg = GymnasiumEnvConfig(id="FrozenLake-v1", kwargs={"is_slippery": True},  # drawn from the env's generator
                             contexts={"west": {"kwargs": {"desc": WEST}}, "east": {"kwargs": {"desc": EAST}}})
    actions = [DOWN, DOWN, RIGHT, DOWN, LEFT, DOWN, UP, RIGHT] * 3
    plain, drawn = GymnasiumEnv(cfg), GymnasiumEnv(cfg)
    frames: list[np.ndarray] = []
    assert drawn.record_frames(frames.append) == 4.0  # FrozenLake's render_fps
    for context in ("east", "west"):
        for seed in (0, 1):
            frames.clear()
            first = (plain.reset(seed=seed, options={"opponent_policy": context}),
                     drawn.reset(seed=seed, options={"opponent_policy": context}))  # fmt: skip
            assert first[0] == first[1] and len(frames) == 1
            steps = 0
            for a in actions:
                a_plain, a_drawn = plain.step(a), drawn.step(a)
                steps += 1
                assert a_plain == a_drawn and len(frames) == 1 + steps
                if a_plain[2] or a_plain[3]:
                    break
            assert {f.shape for f in frames} == {(320, 320, 3)}  # 5 x 5 cells of 64 pixels, the same size all along
            assert {f.dtype for f in frames} == {np.dtype(np.uint8)}
            assert len({f.tobytes() for f in frames}) > 1  # the elf moves
    # the two maps differ in their goal corner: the first pictures differ
    pics = {}
    for context in ("west", "east"):
        frames.clear()
        drawn.reset(seed=0, options={"opponent_policy": context})
        pics[context] = frames[0]
    assert not np.array_equal(pics["west"], pics["east"])
    assert drawn.record_frames(None) is None
    frames.clear()
    drawn.reset(seed=0, options={"opponent_policy": "west"})
    drawn.step(DOWN)
    assert frames == []  # stopped: nothing more is drawn
    drawn.close()
    plain.close()


def test_an_environment_without_pictures_gives_none():
    env = GymnasiumEnv(GymnasiumEnvConfig(id="modlearn-test/Shifted-v0"))
    frames: list = []
    assert env.record_frames(frames.append) is None
    env.reset(seed=0)
    env.step(1)
    assert frames == []


@pytest.mark.skipif(not _schedule_accepts_contexts(), reason="the core's check_schedule reads the environment class's "
                    "opponent_policies, not the config's: the contexts' names are refused (core change needed)")
def test_modlearn_replay_draws_a_gymnasium_run(tmp_path):
    pytest.importorskip("pygame", reason="the toy-text pictures need pygame (the plugin's video extra)")
    imageio = pytest.importorskip("imageio.v2", reason="replay writes videos with imageio (modlearn[video])")
    from modlearn import api

    run = api.train(EXAMPLE, run_dir=tmp_path / "run", overrides=["schedule.0.trials=30", "schedule.1.trials=30",
                                                                   "schedule.2.trials=10"])  # fmt: skip
    res = api.replay(run.directory, tmp_path / "lake.gif", opponent="east", trials=2)
    frames = imageio.mimread(tmp_path / "lake.gif", memtest=False)
    assert res["fps"] == 4.0 and [t["opponent"] for t in res["trials"]] == ["east", "east"]
    # a picture at the reset and one per step, each with the band below it
    assert len(frames) == res["frames"] == sum(t["steps"] + 1 for t in res["trials"])
    from modlearn.replay import BAND

    assert {np.asarray(f).shape[:2] for f in frames} == {(-(-(320 + BAND) // 16) * 16, 320)}  # picture, band, padding


def test_a_renderer_that_fails_is_named_with_its_context(monkeypatch):
    env = GymnasiumEnv(corners())
    assert env.record_frames(lambda frame: None) == 4.0
    for drawing in env._drawing.values():
        monkeypatch.setattr(drawing, "render", lambda: (_ for _ in ()).throw(ImportError("no module named 'pygame'")))
    with pytest.raises(ValueError, match=re.escape("environment.contexts.west (FrozenLake-v1): render() failed: "
                                                   "ImportError: no module named 'pygame' (pictures of the toy-text "
                                                   "tasks need pygame: pip install 'modlearn-env_gymnasium[video]')")):
        env.reset(seed=0, options={"opponent_policy": "west"})
    for drawing in env._drawing.values():
        monkeypatch.setattr(drawing, "render", lambda: np.zeros((4, 4), np.uint8))
    with pytest.raises(ValueError, match=re.escape("environment.contexts.east (FrozenLake-v1): render() gave an array "
                                                   "of shape (4, 4) and dtype uint8, not an H x W x 3 uint8 picture")):
        env.reset(seed=0, options={"opponent_policy": "east"})
    env.close()
