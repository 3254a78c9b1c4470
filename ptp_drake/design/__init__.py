"""The layout designer (``ptp-drake design``): the laser layout of the ring family that best survives a user's
tolerances, searched by differential evolution over batched campaigns and verified on the Drake route."""
