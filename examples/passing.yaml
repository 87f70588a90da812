# The paper's experiment (section 4.1) with the learner of docs/results.md: the multi-module
# learner and the learning schedule. The paper's agent as written is the fig7 condition
# `multi_sched_paper` (modlearn experiment fig7 --conditions multi_sched_paper).
name: multi_sched
seed: 0
output_dir: runs
environment:
  kind: pymunk_passing
agent:
  max_modules: 8
  new_module:
    enabled: true
    feed_steps: 60
    hold_doubtful: 0   # each trial enters its module's model at once
  opening:
    action: 13         # hold (0, 0, 0) at a trial's start until the state changes: see the blocker first ...
    min_modules: 2     # ... once there are two modules to choose between; a single module acts at once
  predictor:
    kind: counts
  planner:
    kind: dp_robust
    gamma: 0.99
    epsilon: 0.0       # explore by the model alone: a pair never tried is worth unknown_value
    return_weight: 1.0 # observed returns weigh m / (m + 1) against eq. 3's model value (m: the pair's trials)
    unknown_value: 0.3 # above a known quick failure by the step costs of ~30 steps: a module goes that far to try a pair
    stuck_after: 4     # a pair that kept the state 4 times in a row in a trial keeps it for the trial: a settled blocker does not move again
  gate:
    kind: fit
    window: 10
    lam: 1.0
    state_changes: true  # p_i^t of a change of state: self-loops of a held action say nothing about the opponent
    min_known: 3       # the opening's pair (3 held steps and the reveal) is enough known evidence to condemn a module
    outcome_alarm: 20.0  # a run of failed trials where a module used to succeed also shows it wrong (CUSUM)
schedule:
  - {trials: 250, opponent: block_right}
  - {trials: 250, opponent: block_left}
  - {trials: 500, opponent: random, choices: [block_left, block_right]}
