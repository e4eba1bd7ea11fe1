"""onboard/node"""
