"""tentacle_driver: the rig's Dynamixel XM430 winch servos over Protocol 2.0.

Only what runs on the rig. Pure modules (no ROS): :mod:`control_table` (XM430 items and
units), :mod:`safety` (command checks, limits, overload, unit conversions), :mod:`config`,
:mod:`driver_core` (the driver over dynamixel-sdk). ROS shell: :mod:`driver_node`. The
emulated bus that stands in for the servos is :mod:`tentacle_sim.emulator`.
"""
