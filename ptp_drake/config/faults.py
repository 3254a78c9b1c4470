"""What goes wrong in the loop (``Scenario.faults``): image latency in frames and the probability of a lost frame."""

import dataclasses as dc

from ..errors import ConfigError
from ..validation import check_fields, check_number, show

#: Largest latency accepted (frames): beyond it no gain of interest is stable (max gain ~ 1/(T N)).
MAX_LATENCY_FRAMES = 50


@dc.dataclass
class FaultConfig:
    """Faults of a sampled loop (period T > 0).

    ``latency_frames`` N: the twist applied on [t_k, t_k+1) is the one computed from the image of
    t_(k-N) (zero before the first N frames have been processed). ``drop_rate`` P: each frame is lost
    with probability P (Drake ``RandomSource``, seeded by ``Scenario.seed``); for a lost frame the
    controller keeps its last command.
    """

    latency_frames: int = 0
    drop_rate: float = 0.0

    @property
    def active(self) -> bool:
        """True when a fault system has to be added to the loop."""
        return self.latency_frames > 0 or self.drop_rate > 0

    def validate(self, period: float = 0.04) -> "FaultConfig":
        """ConfigError naming the field and its range; faults need a sampled loop (period > 0)."""
        check_fields(self, "faults.")
        if not 0 <= self.latency_frames <= MAX_LATENCY_FRAMES:
            raise ConfigError(
                f"faults.latency_frames: must be an integer in [0, {MAX_LATENCY_FRAMES}] frames, got {show(self.latency_frames)}"
            )
        check_number(self.drop_rate, "faults.drop_rate", 0.0, 1.0, hi_open=True)
        if self.active and not period > 0:
            raise ConfigError("faults: latency and lost frames need a sampled loop (period > 0)")
        return self

    def to_json(self) -> dict:
        """The fields for summary.json."""
        return {"latency_frames": int(self.latency_frames), "drop_rate": float(self.drop_rate)}
