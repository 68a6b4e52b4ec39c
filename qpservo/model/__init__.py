"""What the controller knows of the world: the pinhole camera, the robot's kinematics and
the online estimate of each camera's projection matrix."""
