"""Docstrings, in the spirit of python-control's docstring test.

Rule 1: every public module-level function and class of ``ptp_drake`` (name without a leading
underscore, defined in that module) and every public method or property defined in such a class
has a docstring (an override may inherit its base class's docstring, as ``inspect.getdoc`` does).

Rule 2: in the modules that implement the paper's formulas (``PAPER_FORMULA_MODULES``) every public
function and class cites the equation it implements ("eq. N" / "eqs. N-M"), unless it is listed in
``NOT_A_PAPER_FORMULA`` with the reason.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re

import pytest

import ptp_drake

#: Modules whose public functions implement formulas of the paper.
PAPER_FORMULA_MODULES = (
    "ptp_drake.analytic",
    "ptp_drake.camera",
    "ptp_drake.control",
    "ptp_drake.features.area_angles",
    "ptp_drake.features.decoupled",
    "ptp_drake.features.plane",
    "ptp_drake.features.points",
    "ptp_drake.geometry",
    "ptp_drake.global_analysis",
    "ptp_drake.interaction",
    "ptp_drake.plane_fit",
)

#: Public names of those modules that are not a formula of the paper, and why.
NOT_A_PAPER_FORMULA = {
    "ptp_drake.camera.pose_to_vector": "packs an X_WC port value",
    "ptp_drake.camera.vector_to_pose": "unpacks an X_WC port value",
    "ptp_drake.camera.check_in_image": "the image-bounds test of a run, no formula",
    "ptp_drake.camera.distort": "OpenCV's lens distortion, not in the paper (a pinhole there)",
    "ptp_drake.camera.undistort": "the inverse of OpenCV's lens distortion, not in the paper",
    "ptp_drake.camera.undistort_pixels": "undistorted pixels of OpenCV's camera model, not in the paper",
    "ptp_drake.camera.check_undistortion": "the invertibility test of OpenCV's lens over the image, not in the paper",
}

EQUATION = re.compile(r"\beqs?\.\s*\d+", re.IGNORECASE)


def _modules():
    for info in pkgutil.walk_packages(ptp_drake.__path__, "ptp_drake."):
        if info.name.endswith("__main__"):
            continue  # runs the command line on import
        yield importlib.import_module(info.name)


def _public_objects():
    """(qualified name, object, module name) of every public function, class, method and property."""
    for mod in _modules():
        for name, obj in sorted(vars(mod).items()):
            if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                continue
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            yield f"{mod.__name__}.{name}", obj, mod.__name__
            if inspect.isclass(obj):
                for attr, raw in sorted(vars(obj).items()):
                    if attr.startswith("_"):
                        continue
                    fn = raw.fget if isinstance(raw, property) else getattr(raw, "__func__", raw)
                    if inspect.isfunction(fn) and fn.__module__ == mod.__name__:
                        yield f"{mod.__name__}.{name}.{attr}", getattr(obj, attr), mod.__name__


PUBLIC = list(_public_objects())


def _doc(obj) -> str:
    if isinstance(obj, property):
        return inspect.getdoc(obj.fget) or ""
    return inspect.getdoc(obj) or ""


def test_the_rule_sees_the_package():
    names = {n for n, _, _ in PUBLIC}
    # a function, a class, a method and a property of known modules, and every formula module
    for expected in (
        "ptp_drake.geometry.intersect_plane",
        "ptp_drake.config.scenario.Scenario",
        "ptp_drake.config.scenario.Scenario.validate",
        "ptp_drake.simulate.SimulationResult.converged",
    ):
        assert expected in names
    assert {m for _, _, m in PUBLIC} >= set(PAPER_FORMULA_MODULES)
    assert set(NOT_A_PAPER_FORMULA) <= names


def test_every_public_function_and_class_has_a_docstring():
    missing = [n for n, obj, _ in PUBLIC if not _doc(obj).strip()]
    assert not missing, "no docstring: " + ", ".join(missing)


def test_paper_formulas_cite_their_equation():
    missing = [
        n
        for n, obj, m in PUBLIC
        if m in PAPER_FORMULA_MODULES
        and n.count(".") == m.count(".") + 1  # module-level functions and classes
        and n not in NOT_A_PAPER_FORMULA
        and not EQUATION.search(_doc(obj))
    ]
    assert not missing, "cite the paper's equation (eq. N) or list in NOT_A_PAPER_FORMULA: " + ", ".join(missing)


@pytest.mark.parametrize("doc,cites", [("Eq. 52 for N images", True), ("eqs. 136-141", True), ("Section 4", False)])
def test_the_equation_pattern(doc, cites):
    assert bool(EQUATION.search(doc)) is cites
