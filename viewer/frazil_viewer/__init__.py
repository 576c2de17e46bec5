"""Frazil viewer bridge: Zenoh job streams -> Rerun recordings (docs/viewer.md)."""
__version__ = "0.1.0"
