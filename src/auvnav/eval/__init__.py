"""Trajectory evaluation: alignment, ATE, RPE, drift, NEES/NIS (layer L5)."""
