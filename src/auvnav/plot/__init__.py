"""Figures (the only code besides report that imports matplotlib; layer L6)."""
