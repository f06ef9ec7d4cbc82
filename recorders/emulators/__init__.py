"""The rig's devices emulated on pseudo-terminals: SCIP 2.0 laser, MaxSonar ring, odometry board.

Each emulator speaks its device's wire protocol, paces its own output, measures the simulator's
world along a trajectory and injects faults on request; the real drivers record through them.
"""
