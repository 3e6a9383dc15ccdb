"""The simulator: the world, the robot's sensors and its platform (only experiments/ uses it)."""
