"""Calibration observations: OBS.csv (``view,nx,ny,nz,d,laser,u,v``), its checks, and observations made from geometry.

Each row is the pixel (u, v) of laser ``laser`` (1-4, or 1..N for a layout of N lasers) in view ``view``, whose
plane is n.p + d = 0 in the camera frame (n a unit normal, d in m), known from a calibration target or from the
robot's kinematics. Rows may be missing (a spot not seen). :func:`check_observations` refuses, with the reason, the
inputs from which the lines cannot be estimated, before any fitting.
"""

import csv
import dataclasses as dc
import gzip
import io
import math
import warnings
from pathlib import Path

import numpy as np

from ..camera import project, undistort
from ..config import Intrinsics
from ..errors import ConfigError

#: Exact header of OBS.csv.
HEADER = ("view", "nx", "ny", "nz", "d", "laser", "u", "v")
#: |n| must be 1 within this.
UNIT_TOL = 1e-6
#: Two views whose planes differ by less than this (normal components, d in m) count as the same plane.
SAME_PLANE_TOL = 1e-6
#: A laser whose back-projected spots all lie within this distance (m) of each other gives no line.
MIN_SPREAD_M = 0.01
#: Largest observation file: the fit holds about BYTES_PER_ROW_FIT bytes a row (the rows, the residuals and the
#: Jacobian of the refinement; measured by benchmarks/calibrate_large.py), so 2e6 rows stay under about 2 GiB.
MAX_OBSERVATION_ROWS = 2_000_000
BYTES_PER_ROW_FIT = 1000
#: A row of 8 numbers written with 17 significant digits takes about 200 bytes.
MAX_OBSERVATION_BYTES = 400 * MAX_OBSERVATION_ROWS
#: Largest --simulate view plans: analytic views make 4 rows each; a rendered view renders and detects an image
#: (0.1-0.5 s each on this machine).
MAX_VIEWS = MAX_OBSERVATION_ROWS // 4
MAX_RENDERED_VIEWS = 2000


@dc.dataclass
class Observations:
    """One row per seen spot: view id, plane (n, d) in the camera frame, laser (1..N), pixel (u, v)."""

    view: np.ndarray
    n: np.ndarray
    d: np.ndarray
    laser: np.ndarray
    uv: np.ndarray

    def __len__(self) -> int:
        return len(self.view)

    def subset(self, keep: np.ndarray) -> "Observations":
        """The rows where ``keep`` (bool mask) is True."""
        return Observations(self.view[keep], self.n[keep], self.d[keep], self.laser[keep], self.uv[keep])

    def views(self) -> np.ndarray:
        """Sorted distinct view ids."""
        return np.unique(self.view)


def read_observations(path: Path | str) -> Observations:
    """Parse OBS.csv (plain text, or gzip-compressed whatever its name); ConfigError naming the row and column of
    any malformed entry. Refused before parsing: a binary file, more than MAX_OBSERVATION_ROWS rows or
    MAX_OBSERVATION_BYTES bytes (decompressed). Parsed by numpy.loadtxt (memory linear in the rows); the line and
    column of an error are found by a second, row-by-row pass."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"observations: file {path} does not exist")
    gz = _is_gzip(path)
    _check_size(path, gz)
    with _open_text(path, gz) as f:
        first = f.readline()
        header = tuple(c.strip() for c in first.rstrip("\r\n").split(",")) if first else ()
        if header != HEADER:
            got = first.strip() or "an empty file"
            raise ConfigError(f"observations: {path} must start with the header {','.join(HEADER)}, got {got}")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
                a = np.loadtxt(f, delimiter=",", dtype=float, ndmin=2, comments=None, encoding=None)
        except ValueError:
            a = None
        except UnicodeDecodeError:
            raise ConfigError(f"observations: {path} is not UTF-8 text") from None
    if a is not None and a.size == 0:
        raise ConfigError(f"observations: {path} has no rows")
    if a is None or a.shape[1:] != (len(HEADER),) or not _integers_ok(a):
        _locate_error(path, gz)
        raise ConfigError(f"observations: {path} is not a CSV of {len(HEADER)} numbers per row")
    return Observations(a[:, 0].astype(int), a[:, 1:4].copy(), a[:, 4].copy(), a[:, 5].astype(int), a[:, 6:8].copy())


def _is_gzip(path: Path) -> bool:
    """True if the file starts with the gzip magic bytes; ConfigError if it is another binary file."""
    with open(path, "rb") as f:
        head = f.read(8192)
    if head[:2] == b"\x1f\x8b":
        return True
    try:
        head.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.start < len(head) - 4:  # not a multi-byte character cut by the 8 kB window
            raise ConfigError(f"observations: {path} is a binary file, not CSV text (UTF-8)") from None
    if b"\x00" in head:
        raise ConfigError(f"observations: {path} is a binary file, not CSV text (NUL bytes)")
    return False


def _open_text(path: Path, gz: bool):
    return gzip.open(path, "rt", newline="", encoding="utf-8") if gz else open(path, newline="", encoding="utf-8")


def _check_size(path: Path, gz: bool) -> None:
    """Count the rows (newlines) and bytes in one streaming pass, stopping past the limits; refuse a file beyond
    them, a corrupt gzip stream or a file that is not UTF-8."""
    rows = size = 0
    try:
        with gzip.open(path, "rb") if gz else open(path, "rb") as f:
            while chunk := f.read(1 << 20):
                rows, size = rows + chunk.count(b"\n"), size + len(chunk)
                if rows > MAX_OBSERVATION_ROWS + 1 or size > MAX_OBSERVATION_BYTES:
                    break
    except (OSError, EOFError) as exc:
        raise ConfigError(f"observations: cannot read {path} (gzip): {exc}") from None
    if rows > MAX_OBSERVATION_ROWS + 1 or size > MAX_OBSERVATION_BYTES:
        raise ConfigError(
            f"observations: {path} has more than {MAX_OBSERVATION_ROWS:,} rows or {MAX_OBSERVATION_BYTES:,} bytes "
            f"(the limit, about {MAX_OBSERVATION_ROWS * BYTES_PER_ROW_FIT / 2**30:.1f} GiB to fit)"
        )


def _integers_ok(a: np.ndarray) -> bool:
    cols = a[:, [0, 5]]
    return bool(np.all(np.isfinite(cols)) and np.all(cols == np.round(cols)))


def _locate_error(path: Path, gz: bool) -> None:
    """Row-by-row pass (nothing kept): ConfigError naming the line and column of the first malformed entry."""
    try:
        with _open_text(path, gz) as f:
            for k, row in enumerate(csv.reader(f), start=1):
                if k == 1 or not row or all(not c.strip() for c in row):
                    continue
                if len(row) != len(HEADER):
                    raise ConfigError(f"observations: {path} line {k} has {len(row)} fields, expected {len(HEADER)}")
                for name, cell in zip(HEADER, row):
                    try:
                        v = float(cell)
                    except ValueError:
                        raise ConfigError(
                            f"observations: {path} line {k}, column {name}: {cell!r} is not a number"
                        ) from None
                    if name in ("view", "laser") and (not math.isfinite(v) or v != int(v)):
                        raise ConfigError(f"observations: {path} line {k}, column {name}: {cell!r} is not an integer")
    except UnicodeDecodeError:
        raise ConfigError(f"observations: {path} is not UTF-8 text") from None


def write_observations(obs: Observations, path: Path | str) -> None:
    """Write OBS.csv (17 significant digits, so a round trip is exact), atomically."""
    from ..outputs import atomic_write_text

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(HEADER)
    for i in range(len(obs)):
        w.writerow(
            [int(obs.view[i])]
            + [f"{v + 0.0:.17g}" for v in obs.n[i]]
            + [f"{obs.d[i] + 0.0:.17g}", int(obs.laser[i])]
            + [f"{v + 0.0:.17g}" for v in obs.uv[i]]
        )
    atomic_write_text(Path(path), buf.getvalue())


def back_project(obs: Observations, intr: Intrinsics) -> np.ndarray:
    """3-D spots (m x 3): each pixel's ray (x, y, 1) t intersected with its view's plane, t = -d / (n . (x, y, 1))."""
    x = _normalize_rows(intr, obs.uv)
    r = np.column_stack([x, np.ones(len(x))])
    t = -obs.d / np.sum(obs.n * r, axis=1)
    return t[:, None] * r


def _normalize_rows(intr: Intrinsics, uv: np.ndarray) -> np.ndarray:
    """Normalized points (m x 2) of m pixels (eq. 66; camera.normalize is the 4-spot form), undistorted with the
    camera's lens (camera.undistort; the pixels are those of a real lens)."""
    x = np.column_stack([(uv[:, 0] - intr.u0) / intr.fku, (uv[:, 1] - intr.v0) / intr.fkv])
    return undistort(intr.distortion, x) if intr.has_distortion() else x


def spots_on_planes(p: np.ndarray, u: np.ndarray, n: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row form of eq. 20: the points p + mu u (m x 3) where rays (rows of p, u) meet planes n.X + d = 0 (rows),
    and a mask of the rows where the ray reaches its plane in front of the camera (n.u > 0, origin on the camera
    side, Z > 0, the convention of geometry.intersect_plane for n pointing away from the camera)."""
    nu = np.sum(n * u, axis=1)
    dist = np.sum(n * p, axis=1) + d
    sign = np.where(d < 0, 1.0, -1.0)  # flip planes written with n towards the camera
    ok = (sign * nu > 1e-9) & (sign * dist < 0)
    mu = -dist / np.where(np.abs(nu) > 1e-12, nu, 1e-12)
    P = p + mu[:, None] * u
    return P, ok & (P[:, 2] > 1e-9)


def check_observations(
    obs: Observations, intr: Intrinsics, min_views: int = 2, image_bounds: bool = True, n_lasers: int = 4
) -> None:
    """ConfigError with the reason if the lines cannot be estimated from ``obs``.

    Refused: non-finite entries, a laser outside 1..``n_lasers`` (1-4 for the paper's cross), a repeated (view,
    laser), a view whose rows disagree on the plane, a normal that is not unit, a plane through the camera centre,
    pixels outside the image, a pixel whose ray meets its plane behind the camera, every view on one plane (one
    depth and tilt), a laser seen in fewer than ``min_views`` views or whose spots do not spread along its line
    (MIN_SPREAD_M). ``image_bounds=False`` accepts pixels outside the image (the unbounded virtual camera of the
    `misaligned` scenario).
    """
    if len(obs) == 0:
        raise ConfigError("observations: no observation")
    planes = _check_entries(obs, n_lasers)
    _check_pixels(obs, intr, image_bounds)
    _check_geometry(obs, intr, planes, min_views, n_lasers)


def _check_entries(obs: Observations, n_lasers: int = 4) -> np.ndarray:
    """Finite entries, lasers 1..n_lasers, no repeated (view, laser), unit normals, one plane per view not through the
    camera centre; returns the planes (n, d) of the views (V, 4), vectorised (linear in the rows)."""
    for name, arr in (("nx,ny,nz", obs.n), ("d", obs.d), ("u,v", obs.uv)):
        bad = ~np.all(np.isfinite(np.reshape(arr, (len(obs), -1))), axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise ConfigError(f"observations: row {i + 1} (view {obs.view[i]}): {name} must be finite numbers")
    bad = (obs.laser < 1) | (obs.laser > n_lasers)
    if bad.any():
        i = int(np.argmax(bad))
        allowed = "1, 2, 3 or 4" if n_lasers == 4 else f"in 1..{n_lasers} (the sensor's lasers)"
        raise ConfigError(
            f"observations: row {i + 1} (view {obs.view[i]}): laser must be {allowed}, got {obs.laser[i]}"
        )
    key = np.lexsort((obs.laser, obs.view))
    same = (np.diff(obs.view[key]) == 0) & (np.diff(obs.laser[key]) == 0)
    if same.any():
        i = int(np.min(key[1:][same]))
        raise ConfigError(f"observations: row {i + 1}: view {obs.view[i]} has laser {obs.laser[i]} twice")
    norms = np.linalg.norm(obs.n, axis=1)
    bad = np.abs(norms - 1.0) > UNIT_TOL
    if bad.any():
        i = int(np.argmax(bad))
        raise ConfigError(
            f"observations: row {i + 1} (view {obs.view[i]}): the normal (nx, ny, nz) = {tuple(obs.n[i])} has norm "
            f"{norms[i]:.9g}; it must be a unit vector (| |n| - 1 | <= {UNIT_TOL:g})"
        )
    plane = np.column_stack([obs.n, obs.d])
    _, first, inv = np.unique(obs.view, return_index=True, return_inverse=True)
    bad = np.max(np.abs(plane - plane[first][inv]), axis=1) > SAME_PLANE_TOL
    if bad.any():
        i = int(np.argmax(bad))
        raise ConfigError(f"observations: row {i + 1}: view {obs.view[i]} has two different planes (n, d)")
    planes = plane[first]
    bad = np.abs(obs.d) < 1e-6
    if bad.any():
        i = int(np.argmax(bad))
        raise ConfigError(
            f"observations: row {i + 1} (view {obs.view[i]}): d = {obs.d[i]} m: the plane passes through the camera centre"
        )
    return planes


def _check_pixels(obs: Observations, intr: Intrinsics, image_bounds: bool) -> None:
    """Pixels inside the image (``image_bounds``) whose rays meet their planes in front of the camera."""
    u, v = obs.uv[:, 0], obs.uv[:, 1]
    bad = ((u < 0) | (u > intr.width) | (v < 0) | (v > intr.height)) & image_bounds
    if bad.any():
        i = int(np.argmax(bad))
        raise ConfigError(
            f"observations: row {i + 1} (view {obs.view[i]}, laser {obs.laser[i]}): pixel ({u[i]:.6g}, {v[i]:.6g}) "
            f"is outside the {intr.width}x{intr.height} image (0 <= u <= {intr.width}, 0 <= v <= {intr.height})"
        )
    x = _normalize_rows(intr, obs.uv)
    nr = np.sum(obs.n * np.column_stack([x, np.ones(len(x))]), axis=1)
    with np.errstate(divide="ignore"):
        t = -obs.d / nr
    bad = ~(t > 0) | ~np.isfinite(t)
    if bad.any():
        i = int(np.argmax(bad))
        raise ConfigError(
            f"observations: row {i + 1} (view {obs.view[i]}, laser {obs.laser[i]}): the pixel's ray meets the plane "
            "behind the camera or not at all; check the sign of d and n (n.p + d = 0, camera frame)"
        )


def _check_geometry(obs: Observations, intr: Intrinsics, all_planes: np.ndarray, min_views: int, n_lasers: int) -> None:
    """More than one plane; every laser seen in ``min_views`` views with spots spread along its line."""
    if len(all_planes) < 2 or np.max(np.ptp(all_planes, axis=0)) <= SAME_PLANE_TOL:
        n0, d0 = all_planes[0, :3], all_planes[0, 3]
        tilt = math.degrees(math.acos(min(1.0, abs(n0[2]))))
        raise ConfigError(
            f"observations: every view has the same plane (distance {abs(d0):.4g} m, tilt {tilt:.3g} deg): each laser "
            "gives one point, not a line; take views at different depths and tilts"
        )
    P = back_project(obs, intr)
    for k in range(1, n_lasers + 1):
        rows = obs.laser == k
        n_views = len(np.unique(obs.view[rows]))
        if n_views < min_views:
            raise ConfigError(
                f"observations: laser {k} is seen in {n_views} view(s); its line needs at least {min_views} views"
            )
        spread = float(np.max(np.linalg.norm(P[rows] - P[rows].mean(axis=0), axis=1))) * 2.0
        if spread < MIN_SPREAD_M:
            raise ConfigError(
                f"observations: the spots of laser {k} lie within {spread * 1e3:.3g} mm of each other (< "
                f"{MIN_SPREAD_M * 1e3:g} mm): its direction is not observable; vary the depth of the views"
            )


@dc.dataclass
class ViewPlan:
    """Calibration views: planes at depths in ``depth_range`` (m, the plane's distance from the camera centre)
    tilted by at most ``max_tilt_deg`` from fronto-parallel."""

    n_views: int = 10
    depth_range: tuple[float, float] = (0.65, 1.2)
    max_tilt_deg: float = 15.0

    def validate(self) -> "ViewPlan":
        """Check the fields; ConfigError naming the field and its range."""
        if not (isinstance(self.n_views, int) and 2 <= self.n_views <= MAX_VIEWS):
            raise ConfigError(f"views: must be an integer in [2, {MAX_VIEWS}] (4 rows a view), got {self.n_views}")
        lo, hi = self.depth_range
        if not (0 < lo <= hi and math.isfinite(hi)):
            raise ConfigError(f"depth_range: needs 0 < min <= max (m), got {self.depth_range}")
        if not (0 <= self.max_tilt_deg < 60):
            raise ConfigError(f"max_tilt_deg: must be in [0, 60) deg, got {self.max_tilt_deg}")
        return self

    def planes(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(n (N, 3), d (N,)): depths evenly spaced over the range, tilt magnitude uniform in [0, max], random azimuth."""
        depth = np.linspace(*self.depth_range, self.n_views)
        tilt = np.radians(rng.uniform(0.0, self.max_tilt_deg, self.n_views))
        az = rng.uniform(0.0, 2.0 * np.pi, self.n_views)
        n = np.column_stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
        return n, -depth


def observations_from_geometry(
    p_CO: np.ndarray,
    u_C: np.ndarray,
    intr: Intrinsics,
    n: np.ndarray,
    d: np.ndarray,
    noise_px: float,
    rng: np.random.Generator,
    image_bounds: bool = True,
) -> Observations:
    """Observations of the rays (p_CO, u_C) on the planes (n, d) projected with ``intr``, Gaussian pixel noise of
    ``noise_px`` on u and v; spots that miss a plane or (``image_bounds``) fall outside the image are dropped. One
    row per laser (the K rows of p_CO, u_C) and view."""
    N, K = len(d), len(p_CO)
    view, laser = np.repeat(np.arange(N), K), np.tile(np.arange(1, K + 1), N)
    nn, dd = np.repeat(n, K, axis=0), np.repeat(d, K)
    P, ok = spots_on_planes(p_CO[laser - 1], u_C[laser - 1], nn, dd)
    uv = project(intr, P) + noise_px * rng.standard_normal((K * N, 2))
    if image_bounds:
        ok &= (uv[:, 0] >= 0.0) & (uv[:, 0] <= intr.width) & (uv[:, 1] >= 0.0) & (uv[:, 1] <= intr.height)
    if not ok.any():
        raise ConfigError("observations: no spot is inside the image in any view")
    return Observations(view[ok], nn[ok], dd[ok], laser[ok], uv[ok])
