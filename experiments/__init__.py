"""Experiments wiring the robot model, estimators and controllers, and writing results."""
