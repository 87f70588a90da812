# The multi-module learner of passing.yaml with return-corrected values (planner dp_robust):
# each (s, a)'s observed returns enter eq. 3 with weight m / (m + 1), m its trials
# (docs/results-base-learner.md). Everything else is passing.yaml's.
name: multi_sched_robust
seed: 0
output_dir: runs
environment:
  kind: pymunk_passing
agent:
  max_modules: 8
  new_module:
    enabled: true
    feed_steps: 60
    hold_doubtful: 3
  opening:
    action: 13
  predictor:
    kind: counts
  planner:
    kind: dp_robust
    gamma: 0.99
    epsilon: 0.0
    return_weight: 1.0   # observed returns weigh m / (m + 1) against the model's eq. 3
  gate:
    kind: fit
    window: 10
    lam: 1.0
    state_changes: true
    min_known: 3
schedule:
  - {trials: 250, opponent: block_right}
  - {trials: 250, opponent: block_left}
  - {trials: 500, opponent: random, choices: [block_left, block_right]}
