# The rig's winch servos for `ros2 run tentacle_driver driver_node` (and the bus_emulator).
# Units: SI (rad, rad/s, rad/s^2, A, s); ticks = encoder counts, 4096 a turn.
# Winch limits are not here: they are the design's winch_limits (file named by `design`).
port: /dev/ttyUSB0            # the U2D2
baudrate: 1000000             # bit/s; every servo's Baud Rate register must match
model: XM430-W350             # the Model Number every ID must report (XM430-W350: 1020)
design: config/designs/paper_initial.yaml
rate_hz: 100.0                # control loop: one sync write + one (fast) sync read a cycle
usb_latency_timer_ms: 4       # the U2D2's FTDI latency timer; the SDK's reply timeout is 2x this + 2 ms
return_delay_time_us: 0       # Return Delay Time(9) written at start-up (factory value 500 us)
profile_velocity_rad_s: 3.0   # Profile Velocity(112): top winch speed of each move
profile_acceleration_rad_s2: 30.0  # Profile Acceleration(108)
current_limit_a: 2.0          # Current Limit(38); the servo enforces it only in current-based modes
overload_current_a: 1.2       # tendon overload: above this, winding further that way is refused
command_timeout_s: 0.5        # watchdog: no winch_commands for this long -> hold position
on_shutdown: hold             # hold (torque stays on at the present position) | disable (torque off)
offline_after_failures: 3     # consecutive unanswered reads before a servo counts as offline
reconnect_period_s: 1.0       # how often an offline servo is pinged
fast_sync_read: auto          # auto: when every servo's firmware has it (v45+) | on | off
winches:                      # winch_1, winch_2, ... in this order
  - id: 1
    zero_offset: 0            # ticks at theta_A = 0 (tendons just taut, chain straight): ~/home writes it
    direction: 1              # +1: positive ticks wind the tendon; -1: they unwind it
  - id: 2
    zero_offset: 0
    direction: 1
