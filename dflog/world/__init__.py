"""The world floor, the lowest: the rig on the robot, blueprints of environments, the shipped
environments, SE(2) geometry and map_server files. It imports only ``dflog.errors``."""
