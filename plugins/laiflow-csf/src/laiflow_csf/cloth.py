"""Cloth-simulation ground filtering on arrays, any up direction, quietly.

The ``cloth-simulation-filter`` package (import name ``CSF``) turns the cloud upside
down and lets a cloth of given resolution and rigidness settle on it; points within
``class_threshold`` of the settled cloth are ground. It assumes +z is up and prints
its progress on the C-level standard output: :func:`cloth_ground` rotates the cloud so
``up`` is +z and silences that output.

The package's cloth step runs its OpenMP loops with races between threads: on a
potted test plant (13 k points) 20 calls with 2 threads gave 4 different ground sets
(1 848 to 1 936 points; 7.4 s in all on this 2-core machine with another process
busy), so the same cloud could get a different soil plane on another run. With one
OpenMP thread every call gave the same set, in 0.49 s for the 20
(``omp_set_num_threads`` on the package's own libgomp, measured 2026-12-22):
:func:`cloth_ground` runs the cloth on one thread.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import glob
import logging
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

__all__ = ["CsfGround", "cloth_ground", "fit_plane", "rotation_to_z"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CsfGround:
    """Result of :func:`cloth_ground`.

    Attributes
    ----------
    is_ground : (N,) ndarray of bool
    normal : (3,) ndarray of float
        Unit normal of the least-squares plane through the ground points, towards ``up``.
    offset : float
        Plane ``normal @ x + offset = 0``, input units.
    rms : float
        Root-mean-square height of the ground points over that plane, input units:
        how uneven the soil is.
    """

    is_ground: np.ndarray
    normal: np.ndarray
    offset: float
    rms: float


def rotation_to_z(up: np.ndarray) -> np.ndarray:
    """Rotation matrix ``R`` (3, 3) with ``R @ up = (0, 0, 1)`` (Rodrigues).

    Parameters
    ----------
    up : (3,) ndarray of float
        Any non-zero vector.
    """
    u = np.asarray(up, dtype=float)
    u = u / np.linalg.norm(u)
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(u, z)
    c = float(u @ z)
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]]) / s
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def fit_plane(points: np.ndarray, *, up: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Least-squares plane through ``points``; normal towards ``up``.

    Parameters
    ----------
    points : (M, 3) ndarray of float, M >= 3
    up : (3,) ndarray of float

    Returns
    -------
    normal : (3,) ndarray of float
    offset : float
    rms : float
        Root-mean-square distance of the points to the plane.
    """
    pts = np.asarray(points, dtype=float)
    centre = pts.mean(axis=0)
    c = pts - centre
    normal = np.linalg.eigh(c.T @ c)[1][:, 0]
    if normal @ np.asarray(up, dtype=float) < 0:
        normal = -normal
    h = c @ normal
    return normal, -float(normal @ centre), float(np.sqrt(np.mean(h * h)))


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Send file descriptor 1 to /dev/null (CSF writes its progress there from C++)."""
    fd = 1  # the C library's stdout, whatever sys.stdout is (pytest capture, notebooks)
    sys.stdout.flush()
    libc = ctypes.CDLL(None)
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            try:
                yield
            finally:
                libc.fflush(None)  # std::cout is synced with C stdio: flush it into /dev/null
                os.dup2(saved, fd)
    finally:
        os.close(saved)


@contextlib.contextmanager
def _one_omp_thread(csf_module: object) -> Iterator[None]:
    """Run the CSF package's OpenMP loops on one thread (their results race with more), then restore."""
    lib = _csf_libgomp(csf_module)
    if lib is None:  # a CSF built without OpenMP (or linked to one we cannot find): nothing to set
        yield
        return
    before = int(lib.omp_get_max_threads())
    lib.omp_set_num_threads(1)
    try:
        yield
    finally:
        lib.omp_set_num_threads(before)


def _csf_libgomp(csf_module: object) -> ctypes.CDLL | None:
    """The libgomp the CSF extension is linked to (the wheel vendors its own copy), or None."""
    here = os.path.dirname(str(getattr(csf_module, "__file__", "")))
    vendored = sorted(glob.glob(os.path.join(here, "cloth_simulation_filter.libs", "libgomp*")))
    path = vendored[0] if vendored else ctypes.util.find_library("gomp")
    if path is None:
        return None
    try:
        return ctypes.CDLL(path)
    except OSError:
        return None


def cloth_ground(
    points: np.ndarray,
    *,
    up: np.ndarray,
    cloth_resolution: float,
    class_threshold: float,
    rigidness: int = 2,
    iterations: int = 500,
    time_step: float = 0.65,
    slope_smooth: bool = False,
    frame_scale: float = 1.0,
) -> CsfGround:
    """Label the soil of a cloud by cloth simulation.

    Parameters
    ----------
    points : (N, 3) ndarray of float, input units
        Not modified.
    up : (3,) ndarray of float
        Direction from the soil towards the plants.
    cloth_resolution : float
        Spacing of the cloth's particles, input units: smaller follows finer bumps but
        sags into gaps under the canopy.
    class_threshold : float
        Largest distance from the settled cloth still counted as ground, input units.
    rigidness : int
        1 (steep, bumpy terrain) to 3 (flat terrain).
    iterations, time_step : int, float
        Cloth simulation steps and step size.
    slope_smooth : bool
        CSF's post-processing of steep slopes.
    frame_scale : float
        Factor from input units to the frame the cloth is simulated in. CSF's particle
        motion per step is absolute and meant for metres: pass metres per input unit.

    Returns
    -------
    CsfGround
    """
    import CSF  # the cloth-simulation-filter package

    pts = np.asarray(points, dtype=float)
    up = np.asarray(up, dtype=float) / np.linalg.norm(up)
    rot = rotation_to_z(up)
    centre = pts.mean(axis=0)
    # CSF's gravity step is in absolute units (tuned for metres): simulate in frame_scale units.
    f = float(frame_scale)
    local = (pts - centre) @ rot.T * f
    csf = CSF.CSF()
    csf.params.bSloopSmooth = bool(slope_smooth)
    csf.params.cloth_resolution = float(cloth_resolution) * f
    csf.params.class_threshold = float(class_threshold) * f
    csf.params.rigidness = int(rigidness)
    csf.params.interations = int(iterations)
    csf.params.time_step = float(time_step)
    ground, rest = CSF.VecInt(), CSF.VecInt()
    with _quiet_stdout(), _one_omp_thread(CSF):
        csf.setPointCloud(np.ascontiguousarray(local))
        csf.do_filtering(ground, rest, False)
    is_ground = np.zeros(len(pts), dtype=bool)
    is_ground[np.fromiter(ground, dtype=np.int64, count=ground.size())] = True
    if is_ground.sum() >= 3:
        normal, offset, rms = fit_plane(pts[is_ground], up=up)
    else:
        normal, offset, rms = up, -float(np.min(pts @ up)), 0.0
    log.debug("CSF: %d of %d points are ground, plane rms %.4g", int(is_ground.sum()), len(pts), rms)
    return CsfGround(is_ground, normal, offset, rms)
