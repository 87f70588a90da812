# Deploy a trained run through a MAVLink autopilot in hardware-in-the-loop mode: the MAVLink drive
# talks to the vehicle (here the fake vehicle: `modlearn deploy ... --emulate`), which integrates
# the commanded body velocity and reports it back as telemetry; that velocity moves the passer in
# the pymunk simulator, and the simulator is the camera.
#
#   modlearn train examples/passing.yaml --max-trials 200 --run-dir /tmp/r --quiet
#   modlearn deploy examples/deploy_mavlink_hil.yaml --run /tmp/r --emulate
#
# On a real robot: the autopilot's link (udpin:0.0.0.0:14550 where a router or MAVProxy sends to this computer, or /dev/ttyACM0 with baud),
# ArduPilot Rover with an omni FRAME_CLASS, SYSID_MYGCS (MAV_GCS_SYSID on 4.6+) = source_system, PILOT_STEER_TYPE as rc.pilot_steer_type, and a camera perception.
rate_hz: 30
episodes: 3
duration_s: 60
seed: 0
auto_kick: true
# the actions' velocities and holding are the trained environment's (its action map)
drive:
  kind: mavlink
  connection: udpout:127.0.0.1:14561
  source_system: 255       # the vehicle's SYSID_MYGCS
  source_component: 191    # onboard computer
  target_system: 1
  target_component: 1
  firmware: ardupilot_rover
  motion: rc_override      # MANUAL + RC override of throttle, lateral, steering: strafes on omni frames
  rc: {throttle_channel: 3, lateral_channel: 4, steering_channel: 1, pwm_min: 1100, pwm_trim: 1500,
       pwm_max: 1900, full_speed: 1.2, full_omega: 3.0}
  # the drive's slew limits match the simulator's passer (3 m/s^2, 12 rad/s^2), as in training
  limits: {max_speed: 1.2, max_omega: 3.0, max_accel: 3.0, max_angular_accel: 12.0}
  kicker: {method: servo, output: 9, pwm_on: 1900, pwm_off: 1100, pulse_s: 0.05}
  heartbeat_timeout_s: 1.0
  watchdog_s: 0.2
  on_heartbeat_loss: hold_disarm
  estop_timeout_s: 2.5     # the forced disarm is re-sent until a HEARTBEAT shows it; unconfirmed this long: DEAD
  # the fake vehicle of --emulate: follows the setpoint quickly, reports at 100 Hz
  emulator: {heartbeat_period_s: 0.2, telemetry_period_s: 0.01, max_accel: 50.0, max_angular_accel: 200.0}
perception:
  kind: sim
  opponent_policy: block_right
