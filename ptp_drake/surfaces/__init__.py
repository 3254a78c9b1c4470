"""The surface the lasers hit, behind one interface (:class:`Surface`): ``plane`` (the paper's), ``sphere``,
``cylinder`` (surfaces/quadric.py) and ``mesh`` (surfaces/mesh.py), registered.

A new surface is one registered subclass (docs/surfaces.md).
"""

# ruff: noqa: I001  (the imports below register the surfaces)
from .base import SURFACES, Pose, Surface, make_surface, register_surface
from .plane import Plane
from .quadric import Cylinder, Quadric, Sphere
from .mesh import Mesh

__all__ = [
    "SURFACES",
    "Cylinder",
    "Mesh",
    "Plane",
    "Pose",
    "Quadric",
    "Sphere",
    "Surface",
    "make_surface",
    "register_surface",
]
