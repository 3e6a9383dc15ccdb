"""Simulation: scenarios, closed- and open-loop runs, their metrics and the depth sources."""
