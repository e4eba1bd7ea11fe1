"""onboard/modes"""
