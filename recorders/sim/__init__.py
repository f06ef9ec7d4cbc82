"""The simulator: a blueprint's world, the physics of the rig's devices, the robot's motion, and
the session that writes it all to a recording (``dflog simulate``)."""
