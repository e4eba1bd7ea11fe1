"""ARC protocol package."""
