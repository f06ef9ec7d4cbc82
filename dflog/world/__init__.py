"""The world floor: the rig on the robot, blueprints of environments, the shipped environments, SE(2) geometry and map_server files. Imports the recording floor at most."""
