"""tentacle_sim: every hardware stand-in of the rig; nothing here runs on the real robot.

The product packages (tentacle_driver, tentacle_vision, tentacle_policy) hold only what runs
on the rig; whatever replaces a piece of hardware lives here, so a dry run and the tests swap
hardware for these without the product code knowing.

* The simulated tentacle: :mod:`sim_chain` (the exact model as servos + camera, pure) and
  :mod:`sim_node` (``ros2 run tentacle_sim sim_node``).
* The servo bus: :mod:`protocol` (Protocol 2.0 packets, stuffing, CRC-16), :mod:`servo` (one
  XM430's control table and motion), :mod:`emulator` (the bus on a pseudo-terminal),
  :mod:`tendon_load` and :mod:`physical_chain` (the chain the winches pull: build errors,
  friction, stretch, backlash), :mod:`chain_process` (that chain stepped in its own process),
  :mod:`bus_process` (the emulated bus in its own process), :mod:`child` (how both start and
  stop), :mod:`emulator_node` (``ros2 run tentacle_sim bus_emulator``); ``emulation-build``
  draws a build.
* The camera: :mod:`renderer` (the chain's tags as the camera sees them), :mod:`trajectory`,
  :mod:`render_node` (``ros2 run tentacle_sim render_publisher``) and :mod:`render_cli`
  (``tentacle-vision-render``).
"""
