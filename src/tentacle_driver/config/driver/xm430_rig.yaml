# The rig's winch servos for `ros2 run tentacle_driver driver_node` (and the bus_emulator).
# Units: SI (rad, rad/s, rad/s^2, A, s); ticks = encoder counts, 4096 a turn.
# Winch limits are not here: they are the design's winch_limits (file named by `design`).
port: /dev/ttyUSB0            # the U2D2
baudrate: 1000000             # bit/s; every servo's Baud Rate register must match
model: XM430-W350             # the Model Number every ID must report (XM430-W350: 1020)
design: config/designs/paper_initial.yaml
rate_hz: 100.0                # control loop: one sync write + one (fast) sync read a cycle
usb_latency_timer_ms: 4       # ms, the FTDI latency timer assumed where the port has none in sysfs (a pty);
                              # a USB serial port's own is read at configure (udev rule: 1 ms)
return_delay_time_us: 0       # Return Delay Time(9) written at start-up (factory value 500 us)
profile_velocity_rad_s: 3.0   # Profile Velocity(112): top winch speed of each move
profile_acceleration_rad_s2: 30.0  # Profile Acceleration(108)
current_limit_a: 2.0          # Current Limit(38): the bound of Goal Current
overload_current_a: 1.2       # software rule: above this, winding further that way is refused
operating_mode: current_based_position  # Operating Mode 5 (multi-turn, current-capped) | extended_position (4)
tension_limit_n: 250.0        # firmware cap: Goal Current(102) = this x R^A / k_t (1.40 A on a 10 mm winch)
bus_watchdog_s: 0.5           # Bus Watchdog(98) while active: the servos stop if the driver is silent this long (0: off)
command_timeout_s: 0.5        # no winch_commands for this long -> hold position
on_shutdown: disable          # disable (torque off: the extension bands relax the chain) | hold (torque on)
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
