"""Calibration targets: board specifications and their detection in images."""
