"""Self-contained HTML reports of a run (layer L7 below the CLI)."""
