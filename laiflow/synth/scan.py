"""Scan models: how a synthetic scene is turned into points (the SCAN axis).

A :class:`ScanModel` names a kind of acquisition and the ranges of its
parameters; :func:`~laiflow.synth.make_scene` (``scan=``) draws one value of
each range per scene from its own seed stream, so the plants, soil and truth
of a seed do not depend on the scan. ``scan=None`` is today's generator, bit
for bit. The named models are in :data:`SCAN_MODELS`; every field is listed,
with units and the kinds it applies to, in the table of :mod:`laiflow.synth`.

Kinds
-----
``mvs``
    The ring of multi-view-stereo cameras of :func:`~laiflow.synth.sampling.sample_views`
    (independent depth noise per point), optionally perturbed afterwards.
``phone``
    A handheld phone orbit (:func:`phone_cameras`) reconstructed by
    photogrammetry (:func:`sample_phone`): foreground fattening at depth
    edges (which also bridges narrow gaps between leaves), mixed
    foreground/background depths at silhouettes, larger and more frequent
    textureless holes, and a decimated (sparse) output.
``tls``
    A terrestrial laser scanner at a few stations (:func:`tls_stations`,
    :func:`sample_tls`): a fixed angular step (density falls with range),
    independent range noise, a range bias per station, mixed pixels where
    the beam straddles an edge, no textureless holes.

Perturbations common to every kind (:func:`perturb_hits`): a smooth
per-camera depth error field (correlated noise), a rigid pose error per
camera, and density and noise multipliers that vary smoothly across the scene.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.ndimage import minimum_filter
from scipy.spatial.transform import Rotation
from scipy.special import ndtr

from laiflow.cloud import PointClass
from laiflow.errors import UsageError
from laiflow.synth.leaf import LeafParams
from laiflow.synth.sampling import MISMATCH_RANGE_M, Camera, RayScene, sample_views
from laiflow.synth.surfaces import Hole, SurfaceSet, draw_holes

__all__ = [
    "SCAN_KINDS",
    "SCAN_MODELS",
    "ScanModel",
    "ScanRun",
    "Scanner",
    "SmoothField",
    "perturb_hits",
    "phone_cameras",
    "sample_phone",
    "sample_tls",
    "tls_stations",
]

logger = logging.getLogger(__name__)

SCAN_KINDS = ("mvs", "phone", "tls")
#: A foreground/background depth jump larger than this is an edge (phone fattening, TLS mixed pixels), metres.
EDGE_JUMP_M = 0.01
#: Phone images are sized so that one pixel spans this much at the mean camera-to-target distance, metres
#: (the cloud is decimated far below this resolution; fattening is sub-pixel where it must be).
PHONE_PIXEL_M = 0.003
#: Smallest and largest phone image width, pixels (4:3 images).
PHONE_WIDTH_PX = (64, 720)
#: A phone camera is pushed outward until it is at least this far from every surface, metres.
PHONE_CLEARANCE_M = 0.1
#: Semi-axis across the blade of a phone hole, as a share of the local half-width.
PHONE_HOLE_ACROSS = (0.3, 0.7)
#: Holes per leaf that has phone holes (inclusive range).
PHONE_HOLES_PER_LEAF = (1, 4)
#: Rays of a TLS beam that straddles an edge (the centre ray plus this many within the beam footprint).
TLS_SUBBEAMS = 4
#: Share of a TLS beam's rays that must hit something for a return.
TLS_MIN_RETURN = 0.4
#: Random Fourier features of the scene-wide fields and of each camera's depth error field.
FIELD_FEATURES = (64, 32)
_SUN = np.array([0.3, -0.4, 0.866])
_NOTHING = np.iinfo(np.int64).min

Range = tuple[float, float]


@dataclass(frozen=True)
class ScanModel:
    """A kind of acquisition and the ranges its parameters are drawn from, per scene.

    Every range is ``(lo, hi)``; a value is drawn uniformly in it once per scene
    (``points_per_plant`` log-uniformly; the integer fields as integers,
    inclusive). ``lo == hi`` fixes the value. Fields that do not apply to
    ``kind`` are ignored; see the table in :mod:`laiflow.synth` for units and
    the kinds each field applies to.

    Raises
    ------
    UsageError
        Unknown kind, a range with ``lo > hi``, or a value out of its domain.
    """

    kind: str = "mvs"
    # every kind
    pose_shift_m: Range = (0.0, 0.0)
    pose_rot_deg: Range = (0.0, 0.0)
    depth_sigma_m: Range = (0.0, 0.0)
    depth_corr_m: Range = (0.02, 0.05)
    density_ratio: Range = (1.0, 1.0)
    noise_ratio: Range = (1.0, 1.0)
    field_length_m: Range = (0.2, 0.5)
    # phone and tls
    edge_mix: Range = (0.0, 0.0)
    # phone
    points_per_plant: Range = (2000.0, 30000.0)
    fatten_m: Range = (0.002, 0.005)
    hole_share: Range = (0.4, 0.8)
    hole_size_m: Range = (0.02, 0.06)
    orbit_distance_m: Range = (0.4, 1.0)
    loops: Range = (1, 2)
    cameras_per_loop: Range = (24, 36)
    fov_deg: Range = (60.0, 70.0)
    # tls
    stations: Range = (1, 3)
    station_distance_m: Range = (1.5, 3.0)
    station_height_m: Range = (1.0, 2.0)
    angular_step_deg: Range = (0.04, 0.08)
    range_sigma_m: Range = (0.001, 0.005)
    range_bias_m: Range = (-0.002, 0.002)
    beam_m: Range = (0.003, 0.006)

    def __post_init__(self) -> None:
        if self.kind not in SCAN_KINDS:
            raise UsageError(f"scan kind must be one of {', '.join(SCAN_KINDS)}, got {self.kind!r}")
        for f in fields(self)[1:]:
            v = getattr(self, f.name)
            if len(v) != 2 or not float(v[0]) <= float(v[1]):
                raise UsageError(f"scan model field {f.name} must be a (lo, hi) range with lo <= hi, got {v!r}")
            if f.name != "range_bias_m" and float(v[0]) < 0:
                raise UsageError(f"scan model field {f.name} must not be negative, got {v!r}")
        positive = ("depth_corr_m", "field_length_m", "fov_deg", "angular_step_deg", "loops", "cameras_per_loop")
        for name in (*positive, "stations", "density_ratio", "noise_ratio", "points_per_plant"):
            if float(getattr(self, name)[0]) <= 0:
                raise UsageError(f"scan model field {name} must be > 0, got {getattr(self, name)!r}")
        if self.density_ratio[0] < 1 or self.noise_ratio[0] < 1:
            raise UsageError("scan model density_ratio and noise_ratio are ratios largest/smallest: they must be >= 1")
        if self.edge_mix[1] > 1:
            raise UsageError(f"scan model edge_mix is a share: it must be <= 1, got {self.edge_mix!r}")
        if self.fov_deg[1] >= 170:
            raise UsageError(f"scan model fov_deg must be < 170, got {self.fov_deg!r}")

    def fields_for_kind(self) -> tuple[str, ...]:
        """Names of the fields that apply to this model's kind, in declaration order."""
        return tuple(f.name for f in fields(self)[1:] if self.kind in _APPLIES[f.name])

    def draw(self, rng: np.random.Generator) -> dict[str, float | int]:
        """One value of every field that applies to ``kind`` (floats; the integer fields as int)."""
        out: dict[str, float | int] = {}
        for name in self.fields_for_kind():
            if name in _PER_ITEM:
                continue
            lo, hi = (float(x) for x in getattr(self, name))
            u = rng.random()
            if name in _INTEGER:
                out[name] = int(np.floor(lo + u * (hi - lo + 1))) if hi > lo else int(lo)
            elif name == "points_per_plant":
                out[name] = float(np.exp(np.log(lo) + u * (np.log(hi) - np.log(lo))))
            else:
                out[name] = lo + u * (hi - lo)
        return out


_ALL = ("mvs", "phone", "tls")
_APPLIES: dict[str, tuple[str, ...]] = {
    **{k: _ALL for k in ("pose_shift_m", "pose_rot_deg", "depth_sigma_m", "depth_corr_m")},
    **{k: _ALL for k in ("density_ratio", "noise_ratio", "field_length_m")},
    "edge_mix": ("phone", "tls"),
    **{k: ("phone",) for k in ("points_per_plant", "fatten_m", "hole_share", "hole_size_m", "orbit_distance_m")},
    **{k: ("phone",) for k in ("loops", "cameras_per_loop", "fov_deg")},
    **{k: ("tls",) for k in ("stations", "station_distance_m", "station_height_m", "angular_step_deg")},
    **{k: ("tls",) for k in ("range_sigma_m", "range_bias_m", "beam_m")},
}
_INTEGER = ("loops", "cameras_per_loop", "stations")
_PER_ITEM = ("hole_size_m", "range_bias_m")  # drawn per hole / per station, not per scene


#: The named scan models (``make_scene(scan=SCAN_MODELS["phone"])``):
#:
#: * ``mvs``: today's ring cameras with no perturbation; the cloud and labels
#:   equal ``scan=None`` (the truth gains the ``scan`` record).
#: * ``mvs-pose``: each camera's pose off by up to 1-5 mm and 0.1-0.5 deg
#:   (ghost double surfaces); ``mvs-pose-2mm`` / ``mvs-pose-5mm``: fixed
#:   levels 2 mm / 0.2 deg and 5 mm / 0.5 deg.
#: * ``mvs-corr``: a smooth depth error field per camera, sigma 2-5 mm,
#:   correlation length 2-5 cm, on top of the independent noise.
#: * ``mvs-field``: density varying 2-6x and noise 1.5-3x smoothly across the scene.
#: * ``phone``: handheld phone orbit, 0.4-1.0 m from the stems, 1-2 loops of
#:   24-36 photos; correlated depth error sigma 3-10 mm (2-5 cm correlation
#:   length), 2 k-30 k points per plant, holes on 40-80 % of the leaves,
#:   edges fattened by 2-5 mm (bridging gaps up to about twice that), 5-20 %
#:   of fattened pixels at a mixed depth, pose error up to 1-5 mm / 0.1-0.5
#:   deg, density 1-3x and noise 1-1.5x across the scene.
#: * ``tls``: laser scanner at 1-3 stations 1.5-3 m away and 1-2 m high,
#:   angular step 0.04-0.08 deg (1.7-3.5 mm at 2.5 m), range noise 1-5 mm, range bias +-2 mm per
#:   station, beam 3-6 mm with 30-70 % of straddling beams giving a mixed range;
#:   ``tls-1``: the same from a single station.
SCAN_MODELS: dict[str, ScanModel] = {
    "mvs": ScanModel("mvs"),
    "mvs-pose": ScanModel("mvs", pose_shift_m=(0.001, 0.005), pose_rot_deg=(0.1, 0.5)),
    "mvs-pose-2mm": ScanModel("mvs", pose_shift_m=(0.002, 0.002), pose_rot_deg=(0.2, 0.2)),
    "mvs-pose-5mm": ScanModel("mvs", pose_shift_m=(0.005, 0.005), pose_rot_deg=(0.5, 0.5)),
    "mvs-corr": ScanModel("mvs", depth_sigma_m=(0.002, 0.005)),
    "mvs-field": ScanModel("mvs", density_ratio=(2.0, 6.0), noise_ratio=(1.5, 3.0)),
    "phone": ScanModel(
        "phone",
        depth_sigma_m=(0.003, 0.010),
        pose_shift_m=(0.001, 0.005),
        pose_rot_deg=(0.1, 0.5),
        density_ratio=(1.0, 3.0),
        noise_ratio=(1.0, 1.5),
        edge_mix=(0.05, 0.2),
    ),
    "tls": ScanModel("tls", edge_mix=(0.3, 0.7)),
    "tls-1": ScanModel("tls", edge_mix=(0.3, 0.7), stations=(1, 1)),
}


class SmoothField:
    """A smooth random scalar field on R^3 with zero mean and unit variance.

    A sum of ``n_features`` random Fourier features (random plane waves):
    ``g(x) = sqrt(2 / K) sum_k cos(w_k . x + phi_k)`` with ``w_k ~ N(0, I / l^2)``,
    whose covariance approaches ``exp(-|r|^2 / (2 l^2))`` (l = ``length_m``).

    Parameters
    ----------
    length_m : float
        Correlation length ``l``, metres.
    n_features : int
    rng : Generator
    """

    def __init__(self, length_m: float, *, n_features: int, rng: np.random.Generator) -> None:
        self.omega = rng.normal(0.0, 1.0 / float(length_m), (int(n_features), 3))
        self.phase = rng.uniform(0.0, 2.0 * np.pi, int(n_features))

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """(M,) field values at (M, 3) points, metres."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        out = np.empty(len(pts))
        for a in range(0, len(pts), 65536):
            out[a : a + 65536] = np.cos(np.einsum("ij,kj->ik", pts[a : a + 65536], self.omega) + self.phase).sum(axis=1)
        return out * np.sqrt(2.0 / len(self.phase))

    def unit(self, points: np.ndarray) -> np.ndarray:
        """(M,) the field mapped to [0, 1] through the normal CDF (uniformly distributed)."""
        return ndtr(self(points))


@dataclass(frozen=True)
class Scanner(Camera):
    """A level terrestrial laser scanner sweeping an azimuth/elevation window at a fixed step.

    ``width`` x ``height`` are the beams in azimuth x elevation; ``fov_deg`` is
    the azimuth span. Angles in degrees, azimuth from +x toward +y, elevation
    from the horizontal.
    """

    az0_deg: float = 0.0
    el0_deg: float = 0.0
    step_deg: float = 0.1

    def angles(self) -> tuple[np.ndarray, np.ndarray]:
        """Azimuths (width,) and elevations (height,) of the beams, radians."""
        az = np.radians(self.az0_deg + self.step_deg * (np.arange(self.width) + 0.5))
        el = np.radians(self.el0_deg + self.step_deg * (np.arange(self.height) + 0.5))
        return az, el

    def rays(self) -> np.ndarray:
        """(height * width, 6) float32 rays, elevation-major (row = elevation)."""
        az, el = self.angles()
        ga, ge = np.meshgrid(az, el)
        d = np.stack([np.cos(ge) * np.cos(ga), np.cos(ge) * np.sin(ga), np.sin(ge)], axis=-1).reshape(-1, 3)
        return np.concatenate([np.broadcast_to(self.eye, d.shape), d], axis=1).astype(np.float32)

    def sees(self, points: np.ndarray) -> np.ndarray:
        """(M,) bool: ``points`` ((M, 3)) lie inside the scanned window."""
        v = np.asarray(points, float) - self.eye
        az = np.degrees(np.arctan2(v[:, 1], v[:, 0]))
        el = np.degrees(np.arctan2(v[:, 2], np.hypot(v[:, 0], v[:, 1])))
        rel = (az - self.az0_deg) % 360.0
        return (
            (rel <= self.step_deg * self.width)
            & (el >= self.el0_deg)
            & (el <= self.el0_deg + self.step_deg * self.height)
        )


def _ball(rng: np.random.Generator, radius: float, n: int) -> np.ndarray:
    """(n, 3) points uniform in the ball of ``radius``."""
    v = rng.normal(size=(n, 3))
    v /= np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
    return v * radius * rng.random((n, 1)) ** (1.0 / 3.0)


def phone_cameras(
    scene: RayScene,
    *,
    bases: np.ndarray,
    top_m: float,
    distance_m: float,
    loops: int,
    per_loop: int,
    fov_deg: float,
    rng: np.random.Generator,
) -> list[Camera]:
    """A handheld orbit: ``loops`` irregular loops of ``per_loop`` photos around the stems.

    Parameters
    ----------
    scene : RayScene
        Used to keep every camera at least ``PHONE_CLEARANCE_M`` from all surfaces.
    bases : (P, 3) ndarray of float, metres
        Stem feet; the orbit is centred on their bounding box.
    top_m : float
        Height of the highest plant point, metres.
    distance_m : float
        Horizontal distance of the orbit from the stems' bounding box (its half-diagonal is added).
    loops, per_loop : int
        Loops (one: 0.9-1.6 x the plant height; two: 0.4-0.9 and 1.1-1.8 x) and photos per loop.
    fov_deg : float
        Horizontal field of view (4:3 images).
    rng : Generator
        Jitters azimuth (+-0.3 step), radius (+-10 %), height (+-5 cm + +-0.1 x the plant
        height) and the aim point (+-3 cm across, 0.25-0.6 x the plant height).

    Returns
    -------
    list of Camera
        The image width follows ``PHONE_PIXEL_M`` at the mean camera-to-aim distance.
    """
    lo, hi = bases[:, :2].min(0), bases[:, :2].max(0)
    centre = 0.5 * (lo + hi)
    radius = float(np.hypot(*(0.5 * (hi - lo)))) + float(distance_m)
    h = max(float(top_m), 0.1)
    bands = [(0.9, 1.6)] if loops == 1 else [(0.4, 0.9), (1.1, 1.8)] + [(0.4, 1.8)] * (loops - 2)
    eyes, aims = [], []
    for band in bands:
        z_loop = rng.uniform(*band) * h
        step = 2.0 * np.pi / per_loop
        az = rng.uniform(0, 2 * np.pi) + step * (np.arange(per_loop) + rng.uniform(-0.3, 0.3, per_loop))
        rad = radius * rng.uniform(0.9, 1.1, per_loop)
        z = z_loop + rng.uniform(-0.05, 0.05, per_loop) + rng.uniform(-0.1, 0.1, per_loop) * h
        eyes.append(np.stack([centre[0] + rad * np.cos(az), centre[1] + rad * np.sin(az), np.maximum(z, 0.15)], 1))
        aim_xy = centre + rng.uniform(-0.03, 0.03, (per_loop, 2))
        aims.append(np.c_[aim_xy, rng.uniform(0.25, 0.6, per_loop) * h])
    eye, aim = np.concatenate(eyes), np.concatenate(aims)
    for _ in range(40):  # step back from leaves the phone would touch
        d, _tri = scene.closest(eye)
        close = d < PHONE_CLEARANCE_M
        if not close.any():
            break
        out = eye[close, :2] - centre
        out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-9)
        eye[close, :2] += 0.03 * out
    dist = float(np.mean(np.linalg.norm(eye - aim, axis=1)))
    width = int(np.clip(round(2.0 * dist * np.tan(np.radians(fov_deg) / 2) / PHONE_PIXEL_M), *PHONE_WIDTH_PX))
    height = max(4, round(0.75 * width))
    return [Camera(eye=e, target=a, fov_deg=float(fov_deg), width=width, height=height) for e, a in zip(eye, aim)]


def tls_stations(
    box: np.ndarray,
    *,
    target: np.ndarray,
    distances_m: ArrayLike,
    heights_m: ArrayLike,
    step_deg: float,
    rng: np.random.Generator,
) -> list[Scanner]:
    """Scanner stations around ``target``, each sweeping the window that frames ``box``.

    Parameters
    ----------
    box : (2, 3) ndarray of float, metres
        Lower and upper corner of what is scanned (plants and the soil under them).
    target : (3,) ndarray of float, metres
        Plot centre; stations are spread evenly in azimuth around it (+-20 deg jitter).
    distances_m, heights_m : (S,) array_like of float
        Horizontal distance from ``target`` and height of each station (pushed out to
        0.3 m beyond the box's half-diagonal when nearer).
    step_deg : float
        Angular step in azimuth and elevation.
    rng : Generator
    """
    dist = np.asarray(distances_m, float)
    n = len(dist)
    half = float(np.hypot(*(0.5 * (box[1, :2] - box[0, :2]))))
    dist = np.maximum(dist, half + 0.3)
    az = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(n) / n + np.radians(rng.uniform(-20, 20, n))
    eyes = np.stack([target[0] + dist * np.cos(az), target[1] + dist * np.sin(az), np.asarray(heights_m, float)], 1)
    corners = np.array([[box[i, 0], box[j, 1], box[k, 2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    out = []
    for e in eyes:
        v = corners - e
        a_c = np.degrees(np.arctan2(target[1] - e[1], target[0] - e[0]))
        rel = (np.degrees(np.arctan2(v[:, 1], v[:, 0])) - a_c + 180.0) % 360.0 - 180.0
        el = np.degrees(np.arctan2(v[:, 2], np.hypot(v[:, 0], v[:, 1])))
        a0, a1 = rel.min() - 1.0, rel.max() + 1.0
        e0, e1 = el.min() - 1.0, min(el.max() + 1.0, 89.0)
        out.append(
            Scanner(
                eye=e,
                target=np.asarray(target, float),
                fov_deg=float(a1 - a0),
                width=max(1, int(np.ceil((a1 - a0) / step_deg))),
                height=max(1, int(np.ceil((e1 - e0) / step_deg))),
                az0_deg=float(a_c + a0),
                el0_deg=float(e0),
                step_deg=float(step_deg),
            )
        )
    return out


def _empty_hits() -> dict[str, list[np.ndarray]]:
    return {k: [] for k in ("points", "surface", "tri", "bary", "shade", "mismatch", "edge", "camera")}


def _stack(out: dict[str, list[np.ndarray]]) -> dict[str, np.ndarray]:
    shapes = {"points": (0, 3), "surface": (0, 3), "bary": (0, 2)}
    return {k: np.concatenate(v) if v else np.zeros(shapes.get(k, (0,))) for k, v in out.items()}


def _disk(radius_px: float) -> np.ndarray:
    r = int(np.floor(radius_px))
    y, x = np.mgrid[-r : r + 1, -r : r + 1]
    return (x**2 + y**2) <= radius_px**2 + 1e-9


def _object_ids(surf: SurfaceSet, tri: np.ndarray, finite: np.ndarray) -> np.ndarray:
    """Per hit: leaf id (>= 0) on a blade, -2 - plant id on a stem, -1 on soil, ``_NOTHING`` on a miss."""
    cls = surf.cls[tri]
    obj = np.where(
        cls == PointClass.LEAF, surf.leaf_id[tri], np.where(cls == PointClass.STEM, -2 - surf.plant_id[tri], -1)
    )
    return np.where(finite, obj, _NOTHING).astype(np.int64)


def _object_edges(depth: np.ndarray, obj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depth edges between different objects in an (H, W) depth image (inf: nothing hit).

    Returns
    -------
    near, both : (H, W) ndarray of bool
        Pixels with a 4-neighbour of another object (or nothing) more than
        ``EDGE_JUMP_M`` farther (the foreground side), and pixels on either side.
    """
    near = np.zeros(depth.shape, bool)
    both = np.zeros(depth.shape, bool)
    for sl_a, sl_b in (
        ((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
        ((slice(1, None), slice(None)), (slice(None, -1), slice(None))),
    ):
        a, b = depth[sl_a], depth[sl_b]
        differ = (obj[sl_a] != obj[sl_b]) & (np.isfinite(a) | np.isfinite(b))
        with np.errstate(invalid="ignore"):
            a_near = differ & (b - a > EDGE_JUMP_M)
            b_near = differ & (a - b > EDGE_JUMP_M)
        near[sl_a] |= a_near
        near[sl_b] |= b_near
        both[sl_a] |= a_near | b_near
        both[sl_b] |= a_near | b_near
    return near, both


def _window_argmin(depth: np.ndarray, idx: np.ndarray, foot: np.ndarray) -> np.ndarray:
    """For flat pixel indices ``idx`` of ``depth`` (H, W): the flat index of the smallest depth in ``foot``."""
    h, w = depth.shape
    y, x = np.divmod(idx, w)
    best = np.full(len(idx), np.inf)
    arg = idx.copy()
    r = foot.shape[0] // 2
    flat = depth.ravel()
    for dy, dx in np.argwhere(foot) - r:
        yy, xx = y + dy, x + dx
        ok = (yy >= 0) & (yy < h) & (xx >= 0) & (xx < w)
        j = np.where(ok, yy * w + xx, 0)
        d = np.where(ok, flat[j], np.inf)
        better = d < best
        best[better], arg[better] = d[better], j[better]
    return arg


def _jittered_rays(cam: Camera, rng: np.random.Generator) -> np.ndarray:
    """(H * W, 6) float32 rays through a uniform random point of each pixel (row-major)."""
    frame = cam.frame().astype(np.float32)
    n = cam.width * cam.height
    px = np.empty((n, 3), np.float32)
    px[:, 0] = np.tile(np.arange(cam.width, dtype=np.float32) - 0.5 * cam.width, cam.height)
    px[:, 1] = np.repeat(np.arange(cam.height, dtype=np.float32) - 0.5 * cam.height, cam.width)
    px[:, :2] += rng.random((n, 2), dtype=np.float32)
    px[:, :2] /= np.float32(cam.focal_px())
    px[:, 2] = 1.0
    dirs = np.einsum("ij,jk->ik", px, frame)
    dirs /= np.sqrt(np.einsum("ij,ij->i", dirs, dirs))[:, None]
    out = np.empty((n, 6), np.float32)
    out[:, :3], out[:, 3:] = cam.eye, dirs
    return out


def _shade(normal: np.ndarray) -> np.ndarray:
    return 0.55 + 0.45 * np.abs(np.einsum("ij,j->i", normal, _SUN))


def _mismatch(t: np.ndarray, share: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    bad = rng.random(len(t)) < share
    jump = rng.uniform(*MISMATCH_RANGE_M, int(bad.sum())) * rng.choice([-1.0, 1.0], int(bad.sum()))
    t = t.copy()
    t[bad] = np.maximum(t[bad] + jump, 0.05)
    return t, bad


def sample_phone(
    scene: RayScene,
    cameras: list[Camera],
    *,
    noise_m: float,
    mismatch: float,
    min_cos: float,
    ground_keep: float,
    fatten_m: float,
    edge_mix: float,
    decimate: float = 1.0,
    keep: Any = None,
    rng: np.random.Generator | int | None = None,
) -> dict[str, np.ndarray]:
    """Points of a photogrammetric reconstruction from phone photos (depth maps fused by union).

    Each pixel (ray jittered inside the pixel) takes its first hit; holes,
    misses and grazing hits (``|cos| < min_cos``) give no depth. A pixel
    within ``fatten_m`` (in pixels at the camera's aim distance; the outermost
    pixel with the fractional probability, so that the reach is right on
    average below a pixel too) of the foreground side of a depth edge between
    two objects, with a depth (along the optical axis) more than
    ``EDGE_JUMP_M`` nearer than its own or when it sees nothing, takes that
    nearer depth, fronto-parallel, along its own ray: the
    foreground is fattened beyond its silhouette, and a gap narrower than
    about ``2 fatten_m`` between two leaves in front of a farther background is
    filled (a bridge). A share ``edge_mix`` of those pixels that see a
    background get a depth uniform between foreground and background (a
    mixed pixel). Textureless holes are neither sources nor targets.

    Parameters
    ----------
    scene : RayScene
    cameras : list of Camera
    noise_m : float
        Independent depth noise std per metre of range.
    mismatch : float
        Share of points displaced 3-15 cm along the ray.
    min_cos : float
    ground_keep : float
        Share of soil points kept.
    fatten_m : float
        Reach of the fattening beyond a silhouette, metres (0: none).
    edge_mix : float
        Share of fattened pixels with a background behind them given a mixed depth.
    decimate : float, optional
        Share of the points kept (at random): the fused cloud decimated.
    keep : callable, optional
        ``keep(points)`` -> (M,) probability of keeping each (M, 3) surface point
        (the density field), applied after ``decimate``; all kept when None.
    rng : Generator or int, optional

    Returns
    -------
    dict of ndarray
        As :func:`~laiflow.synth.sampling.sample_views`, plus ``surface`` (N, 3)
        the noise-free position and ``edge`` (N,) bool (fattened or mixed; their
        labels come from the nearest surface).
    """
    rng = np.random.default_rng(rng)
    out = _empty_hits()
    surf = scene.surfaces
    for ci, cam in enumerate(cameras):
        rays = _jittered_rays(cam, rng)
        hit = scene.cast(rays)
        t = hit["t"]
        finite = np.isfinite(t)
        cos = np.abs(np.einsum("ij,ij->i", hit["normal"], rays[:, 3:].astype(np.float64)))
        hole = np.zeros(len(t), bool)
        fi = np.flatnonzero(finite)
        hole[fi] = surf.in_hole(hit["tri"][fi], hit["bary"][fi])
        src = finite & (cos >= min_cos) & ~hole
        new_t = np.where(src, t, np.nan)
        from_px = np.arange(len(t))
        edge = np.zeros(len(t), bool)
        pixel_m = float(np.linalg.norm(cam.target - cam.eye)) / cam.focal_px()
        radius_px = fatten_m / pixel_m if fatten_m > 0 else 0.0
        if radius_px > 0.0:
            # depth maps hold the depth along the optical axis: fattening extends it fronto-parallel
            zf = rays[:, 3:].astype(np.float64) @ cam.frame()[2]
            own = np.where(finite, t * zf, np.inf)
            foot = _disk(np.ceil(radius_px))
            shape = (cam.height, cam.width)
            obj = _object_ids(surf, hit["tri"], finite)
            near, _both = _object_edges(own.reshape(shape), obj.reshape(shape))
            img = np.where(near.ravel() & src, own, np.inf).reshape(shape)
            dmin = minimum_filter(img, footprint=foot, mode="constant", cval=np.inf).ravel()
            fat_idx = np.flatnonzero(np.isfinite(dmin) & (dmin + EDGE_JUMP_M < own) & ~hole)
            arg = _window_argmin(img, fat_idx, foot)
            # a pixel rho pixels from its source is fattened with probability clip(radius - rho + 1, 0, 1):
            # on average the foreground reaches radius_px pixels beyond its edge, also below one pixel
            (ya, xa), (yf, xf) = np.divmod(arg, cam.width), np.divmod(fat_idx, cam.width)
            rho = np.hypot(ya - yf, xa - xf)
            p_fat = np.clip(radius_px - rho + 1.0, 0.0, 1.0)
            other = (obj[arg] != obj[fat_idx]) & (rng.random(len(fat_idx)) < p_fat)
            fat_idx, arg = fat_idx[other], arg[other]
            z_new = dmin[fat_idx]
            behind = np.isfinite(own[fat_idx])
            mix = behind & (rng.random(len(fat_idx)) < edge_mix)
            z_new[mix] += rng.random(int(mix.sum())) * (own[fat_idx][mix] - z_new[mix])
            new_t[fat_idx], from_px[fat_idx], edge[fat_idx] = z_new / zf[fat_idx], arg, True
        idx = np.flatnonzero(np.isfinite(new_t))
        tri, bary = hit["tri"][from_px[idx]], hit["bary"][from_px[idx]]
        ground = surf.cls[tri] == PointClass.GROUND
        ok = (~ground | (rng.random(len(idx)) < ground_keep)) & (rng.random(len(idx)) < decimate)
        idx, tri, bary = idx[ok], tri[ok], bary[ok]
        d = rays[idx, 3:].astype(np.float64)
        surface = cam.eye + d * new_t[idx, None]
        if keep is not None:
            ok = rng.random(len(idx)) < keep(surface)
            idx, tri, bary, d, surface = idx[ok], tri[ok], bary[ok], d[ok], surface[ok]
        t_pt = new_t[idx] * (1.0 + rng.normal(0.0, 1.0, len(idx)) * noise_m)
        t_pt, bad = _mismatch(t_pt, mismatch, rng)
        out["points"].append(cam.eye + d * t_pt[:, None])
        out["surface"].append(surface)
        out["tri"].append(tri)
        out["bary"].append(bary)
        out["shade"].append(_shade(hit["normal"][from_px[idx]]))
        out["mismatch"].append(bad)
        out["edge"].append(edge[idx])
        out["camera"].append(np.full(len(idx), ci, np.int32))
        logger.debug("phone camera %d: %d rays, %d points (%d at edges)", ci, len(rays), len(idx), edge[idx].sum())
    return _stack(out)


def sample_tls(
    scene: RayScene,
    stations: list[Scanner],
    *,
    range_sigma_m: float,
    beam_m: float,
    edge_mix: float,
    min_cos: float,
    ground_keep: float,
    keep: Any = None,
    rng: np.random.Generator | int | None = None,
) -> dict[str, np.ndarray]:
    """Points of a terrestrial laser scan (first returns, mixed pixels at edges).

    Every beam of each station's angular grid takes its first hit (no
    textureless holes: a laser needs no texture), so density falls with the
    square of the range and leaves hide what is behind them from that station.
    A beam whose range differs by more than ``EDGE_JUMP_M`` from a grid
    neighbour's (or that misses next to a hit) is traced as ``TLS_SUBBEAMS``
    more parallel rays spread over its footprint (diameter ``beam_m``): it
    returns when at least ``TLS_MIN_RETURN`` of its rays hit; when those hits
    straddle a jump, with probability ``edge_mix`` it returns their mean range
    (a mixed pixel between foreground and background), else the nearest.

    Parameters
    ----------
    scene : RayScene
    stations : list of Scanner
    range_sigma_m : float
        Independent range noise std, metres.
    beam_m : float
        Beam footprint diameter, metres.
    edge_mix : float
        Probability that a beam straddling an edge returns the mixed range.
    min_cos, ground_keep : float
        As :func:`sample_phone`.
    keep : callable, optional
        As :func:`sample_phone`.
    rng : Generator or int, optional

    Returns
    -------
    dict of ndarray
        As :func:`sample_phone` (``mismatch`` all False; ``edge`` marks beams
        whose return is not their centre ray's own hit).
    """
    rng = np.random.default_rng(rng)
    out = _empty_hits()
    surf = scene.surfaces
    for ci, st in enumerate(stations):
        rays = st.rays().astype(np.float64)
        hit = scene.cast(rays)
        t = hit["t"]
        shape = (st.height, st.width)
        obj = _object_ids(surf, hit["tri"], np.isfinite(t))
        _near, jump = _object_edges(np.where(np.isfinite(t), t, np.inf).reshape(shape), obj.reshape(shape))
        e_idx = np.flatnonzero(jump.ravel())
        t_ret, tri, bary, normal = t.copy(), hit["tri"].copy(), hit["bary"].copy(), hit["normal"].copy()
        edge = np.zeros(len(t), bool)
        if len(e_idx):
            d = rays[e_idx, 3:]
            a = np.cross(d, [0.0, 0.0, 1.0])
            a /= np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-12)
            b = np.cross(d, a)
            samples = [(t[e_idx], hit["tri"][e_idx], hit["bary"][e_idx], hit["normal"][e_idx])]
            for _ in range(TLS_SUBBEAMS):
                rr = 0.5 * beam_m * np.sqrt(rng.random(len(e_idx)))
                ph = rng.uniform(0, 2 * np.pi, len(e_idx))
                off = (rr * np.cos(ph))[:, None] * a + (rr * np.sin(ph))[:, None] * b
                h = scene.cast(np.concatenate([rays[e_idx, :3] + off, d], axis=1))
                samples.append((h["t"], h["tri"], h["bary"], h["normal"]))
            ts = np.stack([s[0] for s in samples], 1)  # (E, 1 + TLS_SUBBEAMS)
            fin = np.isfinite(ts)
            frac = fin.mean(axis=1)
            tmin = np.where(fin, ts, np.inf).min(axis=1)
            near = np.argmin(np.where(fin, ts, np.inf), axis=1)
            tmax = np.where(fin, ts, -np.inf).max(axis=1)
            tmean = np.where(fin, ts, 0.0).sum(axis=1) / np.maximum(fin.sum(axis=1), 1)
            objs = np.stack([_object_ids(surf, s_[1], np.isfinite(s_[0])) for s_ in samples], 1)
            obj_near = objs[np.arange(len(e_idx)), near]
            apart = (fin & (objs != obj_near[:, None])).any(axis=1)
            straddle = (frac >= TLS_MIN_RETURN) & apart & (tmax - tmin > EDGE_JUMP_M)
            mixed = straddle & (rng.random(len(e_idx)) < edge_mix)
            ret = np.where(frac >= TLS_MIN_RETURN, np.where(mixed, tmean, tmin), np.inf)
            rows = np.arange(len(e_idx))
            t_ret[e_idx] = ret
            tri[e_idx] = np.stack([s[1] for s in samples], 1)[rows, near]
            bary[e_idx] = np.stack([s[2] for s in samples], 1)[rows, near]
            normal[e_idx] = np.stack([s[3] for s in samples], 1)[rows, near]
            edge[e_idx] = np.isfinite(ret) & (mixed | (near != 0))
        cos = np.abs(np.einsum("ij,ij->i", normal, rays[:, 3:]))
        ok = np.isfinite(t_ret) & ((cos >= min_cos) | edge)
        ground = surf.cls[tri] == PointClass.GROUND
        ok &= ~ground | (rng.random(len(ok)) < ground_keep)
        idx = np.flatnonzero(ok)
        d = rays[idx, 3:]
        surface = st.eye + d * t_ret[idx, None]
        if keep is not None:
            sel = rng.random(len(idx)) < keep(surface)
            idx, d, surface = idx[sel], d[sel], surface[sel]
        t_pt = t_ret[idx] + rng.normal(0.0, range_sigma_m, len(idx))
        out["points"].append(st.eye + d * t_pt[:, None])
        out["surface"].append(surface)
        out["tri"].append(tri[idx])
        out["bary"].append(bary[idx])
        out["shade"].append(_shade(normal[idx]))
        out["mismatch"].append(np.zeros(len(idx), bool))
        out["edge"].append(edge[idx])
        out["camera"].append(np.full(len(idx), ci, np.int32))
        logger.debug("tls station %d: %d beams, %d points (%d at edges)", ci, len(rays), len(idx), edge[idx].sum())
    return _stack(out)


def perturb_hits(
    hits: dict[str, np.ndarray],
    cameras: list[Camera],
    *,
    noise_field: SmoothField | None,
    noise_ratio: float,
    depth_sigma_m: float,
    depth_fields: list[SmoothField] | None,
    range_bias_m: np.ndarray | None,
    pose_shift_m: np.ndarray | None,
    pose_rotvec: np.ndarray | None,
) -> dict[str, np.ndarray]:
    """Scene- and camera-level errors applied to sampled points (a new dict; ``hits`` is not changed).

    In order, for the points of camera ``c`` seen along unit rays ``d`` from
    its eye ``e`` at noise-free positions ``s`` (``hits["surface"]``):

    1. the noise of each non-mismatched point is scaled by
       ``m(s) = noise_ratio ** (u(s) - 1/2)`` (``u`` = ``noise_field.unit``);
    2. ``p += d * depth_sigma_m * m(s) * g_c(s)``: camera ``c``'s smooth depth error field;
    3. ``p += d * range_bias_m[c]``;
    4. ``p = e + shift[c] + R_c (p - e)`` with ``R_c`` the rotation of
       ``pose_rotvec[c]`` (radians): the camera's pose error moves all its points rigidly.

    Parameters
    ----------
    hits : dict of ndarray
        ``points``, ``surface`` (N, 3), ``mismatch`` (N,), ``camera`` (N,).
    cameras : list of Camera
    noise_field : SmoothField or None
    noise_ratio : float
    depth_sigma_m : float
    depth_fields : list of SmoothField, one per camera, or None
    range_bias_m : (C,) ndarray or None
    pose_shift_m, pose_rotvec : (C, 3) ndarray or None
    """
    p = hits["points"].copy()
    s = hits["surface"]
    cam = hits["camera"]
    if not len(p):
        return {**hits, "points": p}
    m = np.ones(len(p))
    if noise_field is not None and noise_ratio != 1.0:
        m = noise_ratio ** (noise_field.unit(s) - 0.5)
        ok = ~hits["mismatch"].astype(bool)
        p[ok] = s[ok] + m[ok, None] * (p[ok] - s[ok])
    eyes = np.array([c.eye for c in cameras])
    d = s - eyes[cam]
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    if depth_fields is not None and depth_sigma_m > 0:
        for c in np.unique(cam):
            sel = np.flatnonzero(cam == c)
            p[sel] += d[sel] * (depth_sigma_m * m[sel] * depth_fields[c](s[sel]))[:, None]
    if range_bias_m is not None:
        p += d * range_bias_m[cam][:, None]
    if pose_shift_m is not None and pose_rotvec is not None:
        for c in np.unique(cam):
            sel = np.flatnonzero(cam == c)
            rot = Rotation.from_rotvec(pose_rotvec[c]).as_matrix()
            p[sel] = eyes[c] + pose_shift_m[c] + (p[sel] - eyes[c]) @ rot.T
    return {**hits, "points": p}


class ScanRun:
    """One scene's draw of a :class:`ScanModel`: its values, cameras, samples and truth record.

    Parameters
    ----------
    model : ScanModel
    seed : SeedSequence
        The scene's ``scan`` stream; its children seed, in this order, the
        parameter draw, the phone holes, the cameras, the sampling and the
        per-camera errors, so that e.g. a change of sampling keeps the pose errors.
    """

    def __init__(self, model: ScanModel, seed: np.random.SeedSequence) -> None:
        self.model = model
        self._rng = {
            k: np.random.default_rng(s)
            for k, s in zip(("draw", "holes", "cameras", "sampling", "errors"), seed.spawn(5))
        }
        self.drawn = model.draw(self._rng["draw"])
        self.record: dict[str, Any] = {}

    def holes(self, holes: list[Hole], leaves: list[tuple[int, LeafParams]]) -> list[Hole]:
        """The textureless holes the scan sees: none for ``tls``; the scene's plus larger ones for ``phone``."""
        if self.model.kind == "tls":
            return []
        if self.model.kind == "phone":
            extra = draw_holes(
                leaves,
                fraction=float(self.drawn["hole_share"]),
                rng=self._rng["holes"],
                count=PHONE_HOLES_PER_LEAF,
                along_m=(float(self.model.hole_size_m[0]), float(self.model.hole_size_m[1])),
                across=PHONE_HOLE_ACROSS,
            )
            self.record["n_extra_holes"] = len(extra)
            return [*holes, *extra]
        return holes

    def sample(
        self,
        scene: RayScene,
        *,
        mvs_cameras: list[Camera],
        target: np.ndarray,
        box: np.ndarray,
        bases: np.ndarray,
        n_plants: int,
        density: float,
        noise: float,
        mismatch: float,
        min_cos: float,
        ground_keep: float,
        mvs_rng: np.random.Generator,
    ) -> tuple[dict[str, np.ndarray], list[Camera]]:
        """Cameras of the model and the points they give (with every perturbation applied).

        ``mvs`` samples ``mvs_cameras`` with :func:`~laiflow.synth.sampling.sample_views`
        and ``mvs_rng`` (the scene's own sampling stream, so that an unperturbed
        ``mvs`` model gives today's points).

        Returns
        -------
        hits : dict of ndarray
            As :func:`sample_phone`.
        cameras : list of Camera
            The true cameras (or :class:`Scanner` stations).
        """
        dr, kind, srng = self.drawn, self.model.kind, self._rng["sampling"]
        erng = self._rng["errors"]
        density_field = noise_field = None
        if float(dr["density_ratio"]) > 1.0 or float(dr["noise_ratio"]) > 1.0:
            density_field = SmoothField(float(dr["field_length_m"]), n_features=FIELD_FEATURES[0], rng=erng)
            noise_field = SmoothField(float(dr["field_length_m"]), n_features=FIELD_FEATURES[0], rng=erng)

        def density_keep(points: np.ndarray) -> np.ndarray:
            if density_field is None or float(dr["density_ratio"]) == 1.0:
                return np.ones(len(points))
            return float(dr["density_ratio"]) ** (-density_field.unit(points))

        if kind == "mvs":
            cameras = mvs_cameras
            hits = sample_views(
                scene, cameras, noise_m=noise, mismatch=mismatch, min_cos=min_cos, ground_keep=ground_keep, rng=mvs_rng
            )
            hits["edge"] = np.zeros(len(hits["points"]), bool)
            if density_field is not None and float(dr["density_ratio"]) > 1.0:
                ok = srng.random(len(hits["points"])) < density_keep(hits["surface"])
                hits = {k: v[ok] for k, v in hits.items()}
        elif kind == "phone":
            cameras = phone_cameras(
                scene,
                bases=bases,
                top_m=float(box[1, 2]),
                distance_m=float(dr["orbit_distance_m"]),
                loops=int(dr["loops"]),
                per_loop=int(dr["cameras_per_loop"]),
                fov_deg=float(dr["fov_deg"]),
                rng=self._rng["cameras"],
            )
            target_n = float(dr["points_per_plant"]) * n_plants * density
            q = min(1.0, target_n / max(self._plant_hits(scene, cameras, min_cos, density_keep), 1.0))
            self.record["decimation"] = q
            hits = sample_phone(
                scene,
                cameras,
                noise_m=noise,
                mismatch=mismatch,
                min_cos=min_cos,
                ground_keep=ground_keep,
                fatten_m=float(dr["fatten_m"]),
                edge_mix=float(dr["edge_mix"]),
                decimate=q,
                keep=density_keep if density_field is not None else None,
                rng=srng,
            )
            # Fattened edges add points the estimate did not see: thin to the target.
            n_plant = int((scene.surfaces.plant_id[hits["tri"]] >= 0).sum())
            if n_plant > target_n:
                ok = srng.random(len(hits["points"])) < target_n / n_plant
                hits = {k: v[ok] for k, v in hits.items()}
        else:
            n_st = int(dr["stations"])
            crng = self._rng["cameras"]
            lo_d, hi_d = self.model.station_distance_m
            lo_h, hi_h = self.model.station_height_m
            cameras = list(
                tls_stations(
                    box,
                    target=target,
                    distances_m=[dr["station_distance_m"]] + list(crng.uniform(lo_d, hi_d, n_st - 1)),
                    heights_m=[dr["station_height_m"]] + list(crng.uniform(lo_h, hi_h, n_st - 1)),
                    step_deg=float(dr["angular_step_deg"]) / np.sqrt(density),
                    rng=crng,
                )
            )
            hits = sample_tls(
                scene,
                cameras,  # type: ignore[arg-type]  # every camera here is a Scanner
                range_sigma_m=float(dr["range_sigma_m"]),
                beam_m=float(dr["beam_m"]),
                edge_mix=float(dr["edge_mix"]),
                min_cos=min_cos,
                ground_keep=ground_keep,
                keep=density_keep if density_field is not None else None,
                rng=srng,
            )
        n_cam = len(cameras)
        sigma = float(dr["depth_sigma_m"])
        depth_fields = (
            [SmoothField(float(dr["depth_corr_m"]), n_features=FIELD_FEATURES[1], rng=erng) for _ in range(n_cam)]
            if sigma > 0
            else None
        )
        bias = erng.uniform(*self.model.range_bias_m, n_cam) if kind == "tls" else None
        shift = _ball(erng, float(dr["pose_shift_m"]), n_cam)
        rotvec = _ball(erng, np.radians(float(dr["pose_rot_deg"])), n_cam)
        posed = float(dr["pose_shift_m"]) > 0 or float(dr["pose_rot_deg"]) > 0
        hits = perturb_hits(
            hits,
            cameras,
            noise_field=noise_field,
            noise_ratio=float(dr["noise_ratio"]),
            depth_sigma_m=sigma,
            depth_fields=depth_fields,
            range_bias_m=bias,
            pose_shift_m=shift if posed else None,
            pose_rotvec=rotvec if posed else None,
        )
        self.record["cameras"] = [
            {
                "eye_m": c.eye.tolist(),
                "target_m": c.target.tolist(),
                **(
                    {"pose_shift_m": shift[i].tolist(), "pose_rot_deg": np.degrees(rotvec[i]).tolist()} if posed else {}
                ),
                **({"range_bias_m": float(bias[i])} if bias is not None else {}),
            }
            for i, c in enumerate(cameras)
        ]
        self.record["n_edge_points"] = int(hits["edge"].sum())
        return hits, cameras

    @staticmethod
    def _plant_hits(scene: RayScene, cameras: list[Camera], min_cos: float, weight: Any) -> float:
        """Estimated plant points before decimation, from every camera at 1/4 of the resolution per axis."""
        surf = scene.surfaces
        total = 0.0
        pts_all = []
        for cam in cameras:
            small = Camera(cam.eye, cam.target, cam.fov_deg, max(1, cam.width // 4), max(1, cam.height // 4))
            rays = small.rays()
            hit = scene.cast(rays)
            ok = np.isfinite(hit["t"]) & (np.abs(np.einsum("ij,ij->i", hit["normal"], rays[:, 3:])) >= min_cos)
            ok &= surf.plant_id[hit["tri"]] >= 0
            idx = np.flatnonzero(ok)
            idx = idx[~surf.in_hole(hit["tri"][idx], hit["bary"][idx])]
            pts_all.append(rays[idx, :3] + rays[idx, 3:] * hit["t"][idx, None])
            total += len(idx) * (cam.width * cam.height) / (small.width * small.height)
        pts = np.concatenate(pts_all) if pts_all else np.zeros((0, 3))
        sub = pts[:: max(1, len(pts) // 20000)]
        return total * (float(np.mean(weight(sub))) if len(sub) else 1.0)

    def truth(self, plant_id: np.ndarray, n_plants: int) -> dict[str, Any]:
        """The JSON-able ``scan`` record of the truth (``plant_id``: (N,) per-point plant labels)."""
        name = next((k for k, v in SCAN_MODELS.items() if v == self.model), None)
        ranges = {k: list(v) for k, v in asdict(self.model).items() if k in self.model.fields_for_kind()}
        return {
            "name": name,
            "kind": self.model.kind,
            "ranges": ranges,
            "drawn": dict(self.drawn),
            "points_per_plant": np.bincount(plant_id[plant_id >= 0], minlength=n_plants).tolist(),
            **self.record,
        }
