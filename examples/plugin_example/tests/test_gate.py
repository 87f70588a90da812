import json

import numpy as np
from modlearn.testing import check_gate, gate_input
from modlearn_plugin_example.gate import MosaicGate, MosaicGateConfig


def test_contract():
    check_gate(lambda: MosaicGate(MosaicGateConfig(), seed=0))


def gate_with(n, **cfg):
    gate = MosaicGate(MosaicGateConfig(**cfg))
    for _ in range(n):
        gate.add_module()
    gate.begin_trial()
    return gate


def test_responsibility_is_the_posterior_with_full_persistence():
    gate = gate_with(2, persistence=1.0, floor=0.0, trial_reset=1.0)
    seq = [(0.5, 0.1), (0.2, 0.3), (0.4, 0.05)]
    for p in seq:
        d = gate.step(gate_input(np.array(p), np.array([5, 5])))
    lik = np.prod(np.array(seq), axis=0)
    assert np.allclose(d.signal, lik / lik.sum())
    assert d.selected == 0


def test_follows_a_switch_within_a_trial():
    """Persistence < 1 forgets: after a switch the other module takes over within a few steps."""
    gate = gate_with(2, persistence=0.8)
    for _ in range(200):
        gate.step(gate_input(np.array([0.9, 0.05]), np.array([9, 9])))
    assert gate.current() == 0
    steps = 0
    while gate.current() == 0:
        gate.step(gate_input(np.array([0.05, 0.9]), np.array([9, 9])))
        steps += 1
    assert steps <= 5

    stubborn = gate_with(2, persistence=1.0, floor=0.0)
    for _ in range(200):
        stubborn.step(gate_input(np.array([0.9, 0.05]), np.array([9, 9])))
    for _ in range(5):
        stubborn.step(gate_input(np.array([0.05, 0.9]), np.array([9, 9])))
    assert stubborn.current() == 0  # without forgetting, 200 steps of evidence outweigh 5


def test_unseen_pairs_leave_responsibilities_alone():
    gate = gate_with(2, persistence=1.0, floor=0.0)
    gate.step(gate_input(np.array([0.9, 0.1]), np.array([3, 3])))
    before = gate.responsibility.copy()
    gate.step(gate_input(np.array([1e-6, 0.9]), np.array([0, 0])))
    assert np.allclose(gate.responsibility, before)


def test_new_module_gets_a_share_and_state_round_trips():
    gate = gate_with(1)
    gate.add_module()
    assert np.isclose(gate.responsibility.sum(), 1.0) and gate.responsibility[1] > 0
    twin = MosaicGate()
    twin.load_state_dict(json.loads(json.dumps(gate.state_dict())))
    assert twin.n_modules == 2 and np.allclose(twin.responsibility, gate.responsibility)
