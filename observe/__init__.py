"""ARC beside a stock autopilot: the observer (arc-onboard --observe) and the replay (arc-replay)."""
