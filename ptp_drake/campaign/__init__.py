"""Robustness campaigns: many closed-loop runs over calibration, noise and start-pose distributions."""
