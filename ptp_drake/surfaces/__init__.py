"""The surface the lasers hit, behind one interface (:class:`Surface`): ``plane`` (the paper's), registered.

A new surface (sphere, cylinder, mesh, ...) is one registered subclass (docs/surfaces.md).
"""

# ruff: noqa: I001  (the imports below register the surfaces)
from .base import SURFACES, Pose, Surface, make_surface, register_surface
from .plane import Plane

__all__ = ["SURFACES", "Plane", "Pose", "Surface", "make_surface", "register_surface"]
