"""The control period, defined once (no JAX import: ROS nodes read it before configuring JAX).

Every planner plans and acts on this grid, the headless runner steps by it, and the simulator
(which may integrate at a multiple of it) waits for every car's control on it in lockstep.
"""
CONTROL_HZ = 10  # control ticks per second of sim time
DT = 1.0 / CONTROL_HZ  # s, the control period (== 0.1)
