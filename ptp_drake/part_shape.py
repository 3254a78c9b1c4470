"""The Drake shape of a curved part, for the rendered scene and the illustrations (Meshcat): (shape, X_SG).

Convex sphere and cylinder: Drake's Sphere and Cylinder primitives (their tessellation is inscribed, so it lies
behind the true surface seen from outside, and the spots drawn on the true surface stay visible). Concave ones:
a bowl (the half of the sphere away from the camera) or a trough (the half cylinder), written with trimesh as an
OBJ whose triangles face the centre and whose vertices are pushed out so that every facet lies beyond the true
surface, seen from inside. A mesh part: its file converted to an OBJ with normals by trimesh.
"""

from __future__ import annotations

import hashlib
import os
import tempfile

import numpy as np
from pydrake.geometry import Cylinder, Mesh, Sphere
from pydrake.math import RigidTransform, RollPitchYaw

from .surfaces import Surface

#: Facets around a concave part's circle.
CONCAVE_SECTIONS = 128


def part_shape(surface: Surface, length: float = 2.0):
    """(Drake shape, X_SG) of a curved surface (None for a plane); ``length``: a cylinder's length (m)."""
    cfg = surface.config
    if surface.is_planar:
        return None
    if cfg.kind == "mesh":
        return Mesh(_obj_of(cfg.file)), RigidTransform()
    R, c = cfg.radius, np.array([0.0, 0.0, cfg.radius if cfg.concave else -cfg.radius])
    if not cfg.concave:
        if cfg.kind == "sphere":
            return Sphere(R), RigidTransform(c)
        return Cylinder(R, length), RigidTransform(_to_axis(cfg.axis).rotation(), c)
    return Mesh(_concave_obj(cfg.kind, R, length, cfg.axis)), RigidTransform(c)


def _cache_dir() -> str:
    d = os.path.join(tempfile.gettempdir(), f"ptp_drake_parts_{os.getuid()}")
    os.makedirs(d, exist_ok=True)
    return d


def _concave_obj(kind: str, R: float, length: float, axis: str) -> str:
    """An OBJ, about the centre (axis) in S axes, of the far half (z_S < 0) of a concave sphere (a bowl) or cylinder
    (a trough), facets facing the centre, circumscribed: vertices at R / cos(2 pi / sections), so every facet lies
    beyond the true surface seen from inside."""
    import trimesh

    k = CONCAVE_SECTIONS
    path = os.path.join(_cache_dir(), f"concave_{kind}_{axis}_{R:.9g}_{length:.6g}_{k}.obj")
    if os.path.isfile(path):
        return path
    r = R / np.cos(2 * np.pi / k)
    if kind == "sphere":
        m = trimesh.creation.uv_sphere(radius=r, count=[k, k])
    else:
        m = trimesh.creation.cylinder(radius=r, height=length, sections=k)  # along z
        m.apply_transform(_to_axis(axis).GetAsMatrix4())
        m.update_faces(np.abs(m.face_normals[:, {"x": 0, "y": 1}[axis]]) < 0.5)  # no end caps
    m.update_faces(m.triangles_center[:, 2] < 0.0)  # the far half (the camera is on the +z_S side)
    m.invert()  # facets facing the centre
    tmp = path + f".{os.getpid()}.tmp"
    m.export(tmp, file_type="obj", include_normals=True)
    os.replace(tmp, path)
    return path


def _to_axis(axis: str) -> RigidTransform:
    """The rotation taking z (Drake's cylinder axis) to x_S or y_S."""
    return RigidTransform(RollPitchYaw(-np.pi / 2, 0, 0) if axis == "y" else RollPitchYaw(0, np.pi / 2, 0), [0, 0, 0])


def _obj_of(file: str) -> str:
    """An OBJ copy of the mesh file with its normals (Drake's renderer needs them), written with trimesh and cached
    by content."""
    from .config.surface import load_mesh

    with open(file, "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()[:16]
    path = os.path.join(_cache_dir(), f"mesh_{digest}.obj")
    if not os.path.isfile(path):
        tmp = path + f".{os.getpid()}.tmp"
        load_mesh(file).export(tmp, file_type="obj", include_normals=True)
        os.replace(tmp, path)
    return path
