"""onboard/estimation"""
