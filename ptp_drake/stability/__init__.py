"""Local asymptotic stability at the goal (paper Sections 4.3, 6.2-6.3, 7.2-7.3, 8.3-8.6).

The closed loop e_dot = -lambda M(e) e (eqs. 36-37) is locally asymptotically
stable iff every eigenvalue sigma of M(e*) = C L_s(e*) (C L^)^+ has a positive
real part. Two independent routes give the sigmas, both returning a :class:`StabilityResult`:

* :func:`linearized_sigma` (``linearize.py``): Drake's ``Linearize`` of the continuous free-camera
  servo diagram at the goal pose. The camera state has 6 components, so A has
  the 3 task eigenvalues -lambda sigma_i and 3 structural zeros (the motions
  the plane-to-plane link leaves free, eq. 25). With ``period`` T > 0 it
  linearizes the purely discrete sampled loop instead (DiscreteFreeCameraPlant,
  docs/sampled.md): task eigenvalues z_i = 1 - lambda T sigma_i, stable iff |z_i| < 1.
* :func:`direct_sigma` (``direct.py``): M(e*) built from the interaction matrices: L_s(e*) =
  ds/dx~ (x~*) diag(K_u, K_v, ...) L_x(e*) with L_x the stacked eq. 18 matrices
  of the *actual* sensor at n = (0, 0, 1), D = -Z*, and the intrinsic-error
  scaling of eqs. 69-71.

:func:`direct_sigma_batch` (``batch.py``) is the vectorized direct route (a :class:`BatchStabilityResult`).
"""

from ..geometry import rpy_matrices  # re-exported: the batched RollPitchYaw of the batched routes
from .batch import direct_sigma_batch, spots_interaction_batch
from .config import MIN_GAIN_PERIOD, NoEquilibriumError, StabilityConfig, sensor_and_law
from .direct import closed_loop_matrix, direct_M, direct_sigma, intrinsic_scaling
from .linearize import (
    N_STRUCTURAL_ZEROS,
    STRUCTURAL_TWIST,
    TASK_TWIST,
    goal_pose_vector,
    goal_state,
    linearize_continuous_goal,
    linearized_sampled,
    linearized_sigma,
    tangent_basis,
)
from .results import (
    NO_EQUILIBRIUM,
    STABLE,
    STATUS_NAMES,
    UNSTABLE,
    BatchStabilityResult,
    StabilityResult,
    max_stable_gain,
    pairs,
    sort_eigenvalues,
)

__all__ = [
    "MIN_GAIN_PERIOD",
    "NO_EQUILIBRIUM",
    "N_STRUCTURAL_ZEROS",
    "STABLE",
    "STATUS_NAMES",
    "STRUCTURAL_TWIST",
    "TASK_TWIST",
    "UNSTABLE",
    "BatchStabilityResult",
    "NoEquilibriumError",
    "StabilityConfig",
    "StabilityResult",
    "closed_loop_matrix",
    "direct_M",
    "direct_sigma",
    "direct_sigma_batch",
    "goal_pose_vector",
    "goal_state",
    "intrinsic_scaling",
    "linearize_continuous_goal",
    "linearized_sampled",
    "linearized_sigma",
    "max_stable_gain",
    "pairs",
    "rpy_matrices",
    "sensor_and_law",
    "sort_eigenvalues",
    "spots_interaction_batch",
    "tangent_basis",
]
