"""HIL perception (kinds sim, sim_camera) and the colour-blob detector, validated on the
simulator's rendered omni-camera images against the true state."""

from __future__ import annotations

import numpy as np
from modlearn.hardware import Actuated, BodyVelocity, LifecycleState
from modlearn_sim_pymunk import PassingEnv
from modlearn_sim_pymunk.blobs import detect
from modlearn_sim_pymunk.hil import SimCameraPerception, SimPerception, SimPerceptionConfig
from modlearn_sim_pymunk.render import omni_view


def test_blob_detector_matches_the_true_state():
    env = PassingEnv(hold_action=False, start_position_noise=0.3, start_heading_noise=0.5)
    rng = np.random.default_rng(0)
    n, exact, per = 0, 0, np.zeros(5)
    near = 0
    for t in range(5):
        env.reset(seed=t, options={"opponent_policy": ["block_left", "block_right"][t % 2]})
        while True:
            det = detect(omni_view(env), robot_radius=env.config.robot_radius, mirror_d0=env.config.mirror_d0)
            assert det.state is not None
            got, true = np.array(det.components), np.array(env.state_components())
            per += got == true
            exact += det.state == env.state
            near += np.all(np.abs(got[:2] - true[:2]) <= 1)
            n += 1
            _, _, term, trunc, _ = env.step(int(rng.integers(27)))
            if term or trunc:
                break
    acc = per / n
    print(f"\nblob detector on {n} frames: exact state {exact / n:.3f}, per component {np.round(acc, 3)}")
    assert n > 500
    assert exact / n > 0.88
    assert acc[0] > 0.95 and acc[1] > 0.95 and min(acc[2:]) > 0.97
    assert near / n > 0.995  # a wrong ball cell is a neighbour of the true one


def test_sim_perception_is_actuated_by_the_drive():
    p = SimPerception(SimPerceptionConfig(opponent_policy="block_right"))
    assert isinstance(p, Actuated)
    p.configure()
    p.activate()
    try:
        obs = p.reset(seed=1)
        assert obs.state == obs.raw["true_state"] and not obs.done
        x0, y0, th0 = p.env.view.passer
        for _ in range(30):  # 1 s straight ahead at 0.5 m/s, turning slowly
            p.actuate(BodyVelocity(0.5, 0.0, 0.2), 0, 0.033)
            p.read()
        x1, y1, th1 = p.env.view.passer
        moved = float(np.hypot(x1 - x0, y1 - y0))
        assert 0.35 < moved < 0.55 and 0.1 < th1 - th0 < 0.25
        assert p.observe().info["frames"] == 30
    finally:
        p.close()
    assert p.lifecycle is LifecycleState.UNCONFIGURED


def test_kick_only_from_the_drive():
    p = SimPerception(SimPerceptionConfig())
    p.configure()
    p.activate()
    try:
        p.reset(seed=0)
        ready = False
        for _ in range(120):  # drive into the ball without kicking
            p.actuate(BodyVelocity(0.6, 0, 0), 0, 0.033)
            p.read()
            if p.observe().kick_ready:
                ready = True
                break
        assert ready and p.env.kicks == 0
        p.actuate(BodyVelocity(0.0, 0, 0), 1, 0.033)  # the drive reports a kick
        assert p.env.kicks == 1 and np.hypot(*p.env.view.ball_velocity) > 1.0
    finally:
        p.close()


def test_sim_camera_perception_uses_the_detector():
    p = SimCameraPerception(SimPerceptionConfig(opponent_policy="block_left"))
    p.configure()
    p.activate()
    try:
        p.reset(seed=2)
        for _ in range(20):
            p.actuate(BodyVelocity(0.3, 0.1, 0.3), 0, 0.033)
            p.read()
            obs = p.observe()
            assert obs.raw["detected"] is not None
        assert p.frames_exact / p.frames_seen > 0.7
    finally:
        p.close()
