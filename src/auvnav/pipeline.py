"""Wire a mission bundle through vision, sonar, INS and fusion into a navigation solution (layer L6)."""
