"""Pictures of runs (matplotlib, headless)."""
