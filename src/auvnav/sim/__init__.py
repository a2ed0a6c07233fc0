"""Simulator: truth trajectories, sensor corruption, pool and survey scenarios (layer L4)."""
