"""Readable reference versions of optimised code, importable by the tests."""
