"""Benchmark ECU: production-style feed-forward calibration maps and the map-based ECU node."""
