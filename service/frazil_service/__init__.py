"""Frazil job service: REST API, persistent queue, Zenoh dispatch, results and plots."""
__version__ = "1.0.0"
