"""Imaging-sonar pipeline of paper Section III: ping filter, scans, correlation registration, map (layer L4)."""
