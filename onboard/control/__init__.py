"""onboard/control"""
