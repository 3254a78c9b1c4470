"""Faults in the servo loop: image latency and lost frames (systems, configuration, sampled-loop stability).

:mod:`.config` holds :class:`FaultConfig` (``Scenario.faults``), :mod:`.systems` the discrete
LeafSystems (CommandDelay, FrameDrop) and the hook that inserts them between the controller and the
plant, :mod:`.stability` the sampled-loop analysis with latency (Drake's discrete Linearize).
"""

from ..config.faults import MAX_LATENCY_FRAMES, FaultConfig

__all__ = ["FaultConfig", "MAX_LATENCY_FRAMES"]
