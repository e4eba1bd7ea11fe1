"""harness/scenarios"""
