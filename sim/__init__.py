"""ARC sim package."""
