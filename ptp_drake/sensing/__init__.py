"""Sensing from images: rendering the spots with Drake, image formation, spot detection and identification."""
