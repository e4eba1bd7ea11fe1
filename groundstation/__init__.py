"""ARC groundstation package."""
