"""Error-state Kalman filter, measurement updates, gating and RTS smoother (paper Section IV and beyond; layer L5)."""
