# A short run with the example plugin's components (CI runs it after installing the plugin):
#   pip install ./examples/plugin_example
#   modlearn train examples/plugin_example/train.yaml --quiet --run-dir /tmp/plugin-example-run
# The opponent blocks the right lane, then switches lanes within each trial (switch_lane), then
# is drawn per trial among both and the reactive block_facing; the MOSAIC gate selects modules.
name: plugin_example
seed: 0
environment:
  kind: pymunk_passing
agent:
  max_modules: 4
  new_module: {enabled: true, feed_steps: 30}
  predictor: {kind: counts}
  planner: {kind: dp, gamma: 0.99, epsilon: 0.2, epsilon_visits: 30}
  gate: {kind: mosaic, persistence: 0.9, window: 10}
schedule:
  - {trials: 10, opponent: block_right}
  - {trials: 10, opponent: switch_lane}
  - {trials: 10, opponent: random, choices: [block_right, switch_lane, block_facing]}
run: {checkpoint_every: 10}
