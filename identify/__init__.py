"""Identification from flight logs: what a recorded flight tells about the vehicle's rate dynamics."""
