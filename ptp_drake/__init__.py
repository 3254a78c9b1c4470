"""ptp_drake: plane-to-plane visual servoing with a cross of four lasers, on Drake."""

__version__ = "0.1.0"
