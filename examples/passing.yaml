# The paper's experiment: multi-module learner with the learning schedule (section 4.1).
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
    hold_doubtful: 3   # trials that put their module in doubt stay out of its model until a trial decides
  opening:
    action: 13         # hold (0, 0, 0) at each trial's start until the state changes: see the blocker first
  predictor:
    kind: counts
  planner:
    kind: dp
    gamma: 0.99
    epsilon: 0.0       # explore by the model alone: a pair never tried is worth 0, above any known pair that only costs
  gate:
    kind: fit
    window: 10
    lam: 1.0
    state_changes: true  # p_i^t of a change of state: self-loops of a held action say nothing about the opponent
    min_known: 3       # the opening's pair (3 held steps and the reveal) is enough known evidence to condemn a module
schedule:
  - {trials: 250, opponent: block_right}
  - {trials: 250, opponent: block_left}
  - {trials: 500, opponent: random, choices: [block_left, block_right]}
