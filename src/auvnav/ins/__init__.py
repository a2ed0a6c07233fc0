"""Strapdown inertial navigation in a local NED frame (layer L4)."""
