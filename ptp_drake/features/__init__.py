"""Visual feature sets of the paper behind one interface (:class:`FeatureSet`, ViSP-style).

Feature sets: ``plane`` (gamma, beta, alpha), Section 5; ``points`` (y1, x2, y3, x4), eq. 55;
``points-combination`` f, eq. 74; ``area-angles`` (a_n, alpha13n, alpha24n), Section 7;
``decoupled`` s, eq. 115; ``corrected`` s', eqs. 169-176. A new set is one registered subclass.
"""

# ruff: noqa: I001  (the imports below register the sets in the paper's order)
from .base import (
    FEATURE_SETS,
    SINGULAR_EPS,
    FeatureContext,
    FeatureSet,
    GoalBatch,
    as_feature_set,
    feature_label,
    feature_names,
    make_feature_set,
    plane_from_gba,
    register_feature_set,
    unregister_feature_set,
)
from .plane import PlaneFeatures, plane_features_jacobian
from .points import PointsCombinationFeatures, PointsFeatures
from .area_angles import AreaAnglesFeatures
from .decoupled import CorrectedFeatures, DecoupledFeatures, correction_transform
from .depths import DepthFeatures

__all__ = [
    "FEATURE_SETS",
    "SINGULAR_EPS",
    "AreaAnglesFeatures",
    "CorrectedFeatures",
    "DecoupledFeatures",
    "DepthFeatures",
    "FeatureContext",
    "FeatureSet",
    "GoalBatch",
    "PlaneFeatures",
    "PointsCombinationFeatures",
    "PointsFeatures",
    "as_feature_set",
    "correction_transform",
    "feature_label",
    "feature_names",
    "make_feature_set",
    "plane_features_jacobian",
    "plane_from_gba",
    "register_feature_set",
    "unregister_feature_set",
]
