"""ARC onboard package."""
