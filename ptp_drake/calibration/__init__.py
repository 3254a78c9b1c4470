"""Calibration of the laser cross from observations, and the estimated sensor model file."""
