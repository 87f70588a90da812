# Deploy a trained run over CAN in hardware-in-the-loop mode: the CAN drive talks to the motor
# controllers (here their emulator: `modlearn deploy ... --emulate`), the emulated wheel speeds
# move the passer in the pymunk simulator, and the simulator is the camera.
#
#   modlearn train examples/passing.yaml --max-trials 30 --run-dir /tmp/r --quiet
#   modlearn deploy examples/deploy_can_hil.yaml --run /tmp/r --emulate
#
# On a real robot: interface socketcan, channel can0, and a camera perception instead of `sim`.
rate_hz: 30            # the camera rate (the simulator's frame is 33 ms)
episodes: 3            # trials of the simulator; null: run until Ctrl-C or duration_s
duration_s: 60
seed: 0
auto_kick: true        # request a kick when the ball is in the kick region (the paper's kicker)
# each action's velocity and how long it is held come from the environment the run was trained in
# (its action map: 0.8 m/s, 2 rad/s, held until the state changes, at most 10 frames);
# actions: {max_speed: 0.8, max_omega: 2.0} would rescale the velocities
drive:
  kind: can
  interface: virtual   # python-can's in-process bus; socketcan + vcan0/can0 across processes
  channel: modlearn-hil
  profile: generic     # or odrive (one node per wheel axis, see odrive.node_ids); bitrate: the profile's (odrive 250 kbit/s)
  kinematics:
    wheel_angles_deg: [60, 180, 300]
    wheel_distance: 0.17
    wheel_radius: 0.03
    gear_ratio: 1.0
    invert: [false, false, false]
  limits: {max_speed: 1.2, max_omega: 3.0, max_accel: 3.0, max_angular_accel: 12.0, max_motor_speed: 60.0}
  kicker: {message: kick, pulse_ms: 20}
  watchdog_s: 0.1
  heartbeat_timeout_s: 0.5  # a node silent this long: wheels stopped, disarmed, DEAD (also while the loop hangs)
  estop_timeout_s: 0.5      # the e-stop is re-sent until every node confirms it; unconfirmed this long: DEAD
perception:
  kind: sim            # or sim_camera: the rendered omni image through the colour-blob detector
  opponent_policy: block_right
