"""Drives: the small Drive interface, a registry by name, and its implementations."""
