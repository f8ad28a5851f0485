"""Multi-view-stereo-like sampling of a :class:`~laiflow.synth.surfaces.SurfaceSet`.

Virtual pinhole cameras sit on rings around the plot and look at its centre.
Every pixel casts one ray (open3d ``RaycastingScene``, Embree); the first hit
is what the camera sees, so leaves hidden behind other leaves get no points
from that camera. Each hit becomes a point with

* depth noise along the ray, standard deviation ``noise_m`` per metre of range;
* a miss when it falls in a textureless hole or the surface is seen nearly
  edge-on (``|cos(incidence)| < min_cos``), as stereo matching fails there;
* with probability ``mismatch`` a gross mismatch: displaced along the ray by
  3-15 cm (either way). :func:`point_labels` calls it noise when it ends up
  more than 1 cm from every surface.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from laiflow.cloud import PointClass
from laiflow.synth.surfaces import SurfaceSet

__all__ = ["Camera", "RayScene", "point_labels", "ring_cameras", "sample_views", "visible_area"]

logger = logging.getLogger(__name__)

#: Range of the along-ray displacement of mismatched points, metres.
MISMATCH_RANGE_M = (0.03, 0.15)


@dataclass(frozen=True)
class Camera:
    """A pinhole camera (metres, degrees, pixels)."""

    eye: np.ndarray
    target: np.ndarray
    fov_deg: float
    width: int
    height: int

    def frame(self) -> np.ndarray:
        """(3, 3) rows: right, down, forward unit vectors."""
        f = self.target - self.eye
        f = f / np.linalg.norm(f)
        r = np.cross(f, [0.0, 0.0, 1.0])
        if np.linalg.norm(r) < 1e-9:  # looking straight down
            r = np.array([1.0, 0.0, 0.0])
        r = r / np.linalg.norm(r)
        return np.stack([r, np.cross(f, r), f])

    def focal_px(self) -> float:
        return 0.5 * self.width / np.tan(0.5 * np.radians(self.fov_deg))

    def rays(self) -> np.ndarray:
        """(height * width, 6) float32 rays: eye and unit direction through each pixel centre."""
        r, d, f = self.frame()
        px = (np.arange(self.width) + 0.5 - 0.5 * self.width) / self.focal_px()
        py = (np.arange(self.height) + 0.5 - 0.5 * self.height) / self.focal_px()
        gx, gy = np.meshgrid(px, py)
        dirs = f + gx.reshape(-1, 1) * r + gy.reshape(-1, 1) * d
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        return np.concatenate([np.broadcast_to(self.eye, dirs.shape), dirs], axis=1).astype(np.float32)

    def sees(self, points: np.ndarray) -> np.ndarray:
        """(M,) bool: ``points`` ((M, 3)) project inside the image, in front of the camera."""
        q = (points - self.eye) @ self.frame().T
        z = np.maximum(q[:, 2], 1e-12)
        lim_x = 0.5 * self.width / self.focal_px()
        lim_y = 0.5 * self.height / self.focal_px()
        return (q[:, 2] > 0) & (np.abs(q[:, 0] / z) <= lim_x) & (np.abs(q[:, 1] / z) <= lim_y)


def ring_cameras(
    target: np.ndarray,
    *,
    radius_m: float,
    heights_m: tuple[float, ...],
    n_cameras: int,
    fov_deg: float,
    width: int,
    height: int,
    rng: np.random.Generator | int | None = None,
) -> list[Camera]:
    """Cameras evenly spread over rings around ``target`` (a handheld walk-around).

    Parameters
    ----------
    target : (3,) array_like of float, metres
        Point all cameras look at.
    radius_m : float
        Horizontal distance of the cameras from ``target``.
    heights_m : tuple of float
        Height of each ring; cameras alternate between rings.
    n_cameras : int
        Total number of cameras.
    fov_deg : float
        Horizontal field of view.
    width, height : int
        Image size, pixels.
    rng : Generator or int, optional
        Jitters azimuth (+- a quarter step), radius (+- 5 %) and height (+- 5 cm).
    """
    rng = np.random.default_rng(rng)
    target = np.asarray(target, dtype=float)
    step = 2.0 * np.pi / n_cameras
    az = rng.uniform(0, 2 * np.pi) + step * np.arange(n_cameras) + rng.uniform(-0.25, 0.25, n_cameras) * step
    rad = radius_m * rng.uniform(0.95, 1.05, n_cameras)
    z = np.asarray(heights_m, float)[np.arange(n_cameras) % len(heights_m)] + rng.uniform(-0.05, 0.05, n_cameras)
    eyes = np.stack([target[0] + rad * np.cos(az), target[1] + rad * np.sin(az), z], axis=1)
    return [Camera(eye=e, target=target, fov_deg=fov_deg, width=width, height=height) for e in eyes]


class RayScene:
    """An open3d ray-casting scene over a :class:`SurfaceSet`."""

    def __init__(self, surfaces: SurfaceSet) -> None:
        self.surfaces = surfaces
        self._scene = o3d.t.geometry.RaycastingScene()
        if len(surfaces.triangles):
            # open3d's stub makes dtype and device of Tensor required; they are optional
            vertices = o3d.core.Tensor(surfaces.vertices.astype(np.float32))  # type: ignore[call-overload]
            triangles = o3d.core.Tensor(surfaces.triangles.astype(np.uint32))  # type: ignore[call-overload]
            self._scene.add_triangles(vertices, triangles)

    def cast(self, rays: np.ndarray) -> dict[str, np.ndarray]:
        """First hits of (M, 6) rays: ``t`` (inf on a miss), ``tri``, ``bary`` (M, 2), ``normal`` (M, 3)."""
        if not len(self.surfaces.triangles):
            m = len(rays)
            return {
                "t": np.full(m, np.inf),
                "tri": np.zeros(m, np.int64),
                "bary": np.zeros((m, 2)),
                "normal": np.zeros((m, 3)),
            }
        ans = self._scene.cast_rays(o3d.core.Tensor(np.ascontiguousarray(rays, dtype=np.float32)))  # type: ignore[call-overload]  # open3d stub: dtype/device are optional
        tri = ans["primitive_ids"].numpy().astype(np.int64)
        t = ans["t_hit"].numpy().astype(np.float64)
        tri[~np.isfinite(t)] = 0
        return {
            "t": t,
            "tri": tri,
            "bary": ans["primitive_uvs"].numpy().astype(np.float64),
            "normal": ans["primitive_normals"].numpy().astype(np.float64),
        }

    def closest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (M,) to the nearest surface and that surface's triangle (M,) for (M, 3) points."""
        if not len(self.surfaces.triangles) or not len(points):
            return np.full(len(points), np.inf), np.zeros(len(points), np.int64)
        ans = self._scene.compute_closest_points(o3d.core.Tensor(np.ascontiguousarray(points, dtype=np.float32)))  # type: ignore[call-overload]  # open3d stub: dtype/device are optional
        near = ans["points"].numpy().astype(np.float64)
        return np.linalg.norm(near - points, axis=1), ans["primitive_ids"].numpy().astype(np.int64)


def sample_views(
    scene: RayScene,
    cameras: list[Camera],
    *,
    noise_m: float = 0.002,
    mismatch: float = 0.01,
    min_cos: float = 0.1,
    ground_keep: float = 1.0,
    rng: np.random.Generator | int | None = None,
) -> dict[str, np.ndarray]:
    """Points seen by the cameras, with their labels.

    Parameters
    ----------
    scene : RayScene
    cameras : list of Camera
    noise_m : float, optional
        Depth noise standard deviation per metre of range (0.002: 2 mm at 1 m).
    mismatch : float, optional
        Probability that a hit is a gross mismatch (displaced 3-15 cm along the ray).
    min_cos : float, optional
        Hits seen more obliquely than this ``|cos(incidence)|`` are not reconstructed.
    ground_keep : float, optional
        Share of the ground hits kept (soil is reconstructed more sparsely).
    rng : Generator or int, optional

    Returns
    -------
    dict of ndarray
        ``points`` (N, 3) metres, ``surface`` (N, 3) the noise-free hits, ``tri`` (N,) triangle hit, ``bary`` (N, 2),
        ``shade`` (N,) Lambert factor of the surface, ``mismatch`` (N,) bool,
        ``camera`` (N,) int index of the camera.
    """
    rng = np.random.default_rng(rng)
    keys = ("points", "surface", "tri", "bary", "shade", "mismatch", "camera")
    out: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    sun = np.array([0.3, -0.4, 0.866])
    for ci, cam in enumerate(cameras):
        rays = cam.rays()
        hit = scene.cast(rays)
        cos = np.abs(np.einsum("ij,ij->i", hit["normal"], rays[:, 3:]))
        ok = np.isfinite(hit["t"]) & (cos >= min_cos)
        ground = scene.surfaces.cls[hit["tri"]] == PointClass.GROUND
        ok &= ~ground | (rng.random(len(ok)) < ground_keep)
        idx = np.flatnonzero(ok)
        idx = idx[~scene.surfaces.in_hole(hit["tri"][idx], hit["bary"][idx])]
        t = hit["t"][idx]
        t = t + rng.normal(0.0, 1.0, len(t)) * noise_m * t
        bad = rng.random(len(t)) < mismatch
        jump = rng.uniform(*MISMATCH_RANGE_M, int(bad.sum())) * rng.choice([-1.0, 1.0], int(bad.sum()))
        t[bad] = np.maximum(t[bad] + jump, 0.05)
        d = rays[idx, 3:].astype(np.float64)
        out["points"].append(cam.eye + d * t[:, None])
        out["surface"].append(cam.eye + d * hit["t"][idx, None])
        out["tri"].append(hit["tri"][idx])
        out["bary"].append(hit["bary"][idx])
        out["shade"].append(0.55 + 0.45 * np.abs(hit["normal"][idx] @ sun))
        out["mismatch"].append(bad)
        out["camera"].append(np.full(len(idx), ci, np.int32))
        logger.debug("camera %d: %d rays, %d points", ci, len(rays), len(idx))
    return {k: np.concatenate(v) if v else np.zeros(0) for k, v in out.items()}


def visible_area(scene: RayScene, cameras: list[Camera], points: np.ndarray, *, tol_m: float = 5e-4) -> np.ndarray:
    """Whether surface points are seen (not occluded, inside the image) by at least one camera.

    Parameters
    ----------
    scene : RayScene
    cameras : list of Camera
    points : (M, 3) ndarray of float, metres
        Points lying on the scene's surfaces.
    tol_m : float, optional
        A first hit closer than ``distance - tol_m`` means the point is hidden.

    Returns
    -------
    seen : (M,) ndarray of bool
    """
    seen = np.zeros(len(points), dtype=bool)
    for cam in cameras:
        todo = np.flatnonzero(~seen & cam.sees(points))
        if not len(todo):
            continue
        vec = points[todo] - cam.eye
        dist = np.linalg.norm(vec, axis=1)
        rays = np.concatenate([np.broadcast_to(cam.eye, vec.shape), vec / dist[:, None]], axis=1)
        t = scene.cast(rays)["t"]
        seen[todo[t >= dist - tol_m]] = True
    return seen


def point_labels(
    scene: RayScene, tri: np.ndarray, points: np.ndarray, suspect: np.ndarray, *, far_m: float = 0.01
) -> dict[str, np.ndarray]:
    """Per-point ``cls``, ``leaf_id``, ``plant_id``.

    Parameters
    ----------
    scene : RayScene
    tri : (N,) ndarray of int
        Triangle each point was sampled from.
    points : (N, 3) ndarray of float, metres
    suspect : (N,) ndarray of bool
        Points that may lie off their surface (mismatches, floaters): they take
        the labels of the nearest surface when within ``far_m`` of it, else
        become noise (-1 ids).
    far_m : float, optional
        Distance from every surface beyond which a point is noise.
    """
    surf = scene.surfaces
    tri = np.asarray(tri, dtype=np.int64).copy()
    idx = np.flatnonzero(suspect)
    dist, near = scene.closest(points[idx])
    tri[idx] = near
    cls, leaf, plant = surf.cls[tri].copy(), surf.leaf_id[tri].copy(), surf.plant_id[tri].copy()
    far = idx[dist > far_m]
    cls[far] = PointClass.NOISE
    leaf[far] = -1
    plant[far] = -1
    return {"cls": cls, "leaf_id": leaf, "plant_id": plant}
