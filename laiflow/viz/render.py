"""Off-screen rendering: backend selection, plotters with fixed cameras, PNG images.

VTK picks its OpenGL window class from ``VTK_DEFAULT_OPENGL_WINDOW`` each time a
render window is created. :func:`backend` chooses once per process, before the
first plotter exists: OSMesa (``vtkOSOpenGLRenderWindow``, software, needs
``libOSMesa``), else EGL (``vtkEGLRenderWindow``, needs ``libEGL`` and a
device). Each candidate is *probed in a child process* that renders an 8 x 8
image and reads back a known colour: a broken OpenGL library crashes the
process that tries it (VTK segfaults when ``libOSMesa`` is missing), and a
crashed probe must not take a notebook kernel with it. A value of
``VTK_DEFAULT_OPENGL_WINDOW`` set by the user is respected and not probed.

No display is ever needed: every plotter is ``off_screen=True``.
"""

from __future__ import annotations

import io
import logging
import os
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from laiflow.errors import LaiflowError

__all__ = [
    "BACKENDS",
    "CameraPreset",
    "backend",
    "camera_for",
    "draw_legend",
    "offscreen_plotter",
    "place_camera",
    "probe_backend",
    "save_image",
    "screenshot",
    "select_backend",
    "show",
    "to_png",
]

logger = logging.getLogger(__name__)

ENV = "VTK_DEFAULT_OPENGL_WINDOW"
#: Candidate window classes in order of preference, with a short name.
BACKENDS: tuple[tuple[str, str], ...] = (
    ("osmesa", "vtkOSOpenGLRenderWindow"),
    ("egl", "vtkEGLRenderWindow"),
)
_NAMES = {cls: name for name, cls in BACKENDS}
_chosen: str | None = None

_PROBE = r"""
import os, sys
os.environ["VTK_DEFAULT_OPENGL_WINDOW"] = sys.argv[1]
import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (registers the OpenGL factory)
from vtkmodules.vtkRenderingCore import vtkRenderWindow, vtkRenderer, vtkWindowToImageFilter
from vtkmodules.util.numpy_support import vtk_to_numpy
w = vtkRenderWindow()
w.SetOffScreenRendering(1)
w.SetSize(8, 8)
if w.GetClassName() != sys.argv[1]:
    sys.exit(3)
r = vtkRenderer()
r.SetBackground(1.0, 0.0, 0.0)
w.AddRenderer(r)
w.Render()
f = vtkWindowToImageFilter()
f.SetInput(w)
f.Update()
px = vtk_to_numpy(f.GetOutput().GetPointData().GetScalars())
sys.exit(0 if px.shape[0] == 64 and (px[:, 0] > 250).all() and (px[:, 1] < 5).all() else 4)
"""


def probe_backend(window_class: str, *, timeout: float = 120.0) -> bool:
    """True when ``window_class`` renders a known colour in a child process.

    Parameters
    ----------
    window_class : str
        A VTK OpenGL window class, e.g. ``"vtkOSOpenGLRenderWindow"``.
    timeout : float
        Seconds before the probe counts as failed.
    """
    env = dict(os.environ)
    env[ENV] = window_class
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE, window_class], env=env, capture_output=True, timeout=timeout, check=False
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        logger.debug("render probe %s failed: %s", window_class, exc)
        return False
    if proc.returncode != 0:
        logger.debug(
            "render probe %s: exit %s: %s", window_class, proc.returncode, proc.stderr.decode(errors="replace")[-500:]
        )
    return proc.returncode == 0


def select_backend(probe: Callable[[str], bool] = probe_backend) -> str:
    """Choose the off-screen window class and set ``VTK_DEFAULT_OPENGL_WINDOW``.

    Parameters
    ----------
    probe : callable
        ``probe(window_class) -> bool``; :func:`probe_backend` by default.

    Returns
    -------
    str
        ``"osmesa"``, ``"egl"``, or the user's own class name when the variable was
        already set to something else.

    Raises
    ------
    LaiflowError
        When no candidate renders.
    """
    preset = os.environ.get(ENV)
    if preset:
        return _NAMES.get(preset, preset)
    tried = []
    for name, cls in BACKENDS:
        if probe(cls):
            os.environ[ENV] = cls
            logger.debug("off-screen rendering with %s", cls)
            return name
        tried.append(cls)
        logger.warning("off-screen rendering: %s does not work here, trying the next backend", cls)
    raise LaiflowError(
        f"no off-screen OpenGL backend works ({', '.join(tried)} failed); install libosmesa6 "
        f"(apt-get install libosmesa6) or set {ENV} to a window class that works"
    )


def backend() -> str:
    """The off-screen backend in use (``"osmesa"`` or ``"egl"``), chosen on first call."""
    global _chosen
    if _chosen is None:
        _chosen = select_backend()
    return _chosen


@dataclass(frozen=True)
class CameraPreset:
    """A camera direction relative to the scene's up vector and long horizontal axis.

    ``elevation_deg`` is the angle of the line of sight above the soil plane
    (90 = looking straight down); ``azimuth_deg`` turns the camera about up,
    0 looking across the scene's long axis.
    """

    elevation_deg: float
    azimuth_deg: float = 0.0


PRESETS: dict[str, CameraPreset] = {
    "oblique": CameraPreset(25.0, -30.0),
    "side": CameraPreset(0.0, 0.0),
    "top": CameraPreset(90.0, 0.0),
}


def camera_for(
    points: np.ndarray,
    up: np.ndarray,
    *,
    preset: str | CameraPreset = "oblique",
) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[float, ...]]:
    """Camera direction and robust bounds for ``points`` seen from a preset.

    The long horizontal axis is the first principal axis of the points projected
    on the soil plane, its sign fixed towards +x (then +y): the same scene gives
    the same picture whatever its orientation in the file.

    Parameters
    ----------
    points : (N, 3) ndarray of float, metres
    up : (3,) ndarray of float
        Towards the plants.
    preset : str or CameraPreset
        ``"oblique"``, ``"side"`` or ``"top"``.

    Returns
    -------
    focal : (3,) ndarray, direction : (3,) ndarray (from the focal point to the camera),
    view_up : (3,) ndarray, bounds : (6,) tuple (xmin, xmax, ymin, ymax, zmin, zmax)
        Bounds span the 0.5-99.5 % quantiles, so stray floaters do not shrink the scene.
    """
    p = PRESETS[preset] if isinstance(preset, str) else preset
    up = np.asarray(up, float) / np.linalg.norm(up)
    pts = np.asarray(points, float)
    if len(pts) == 0:
        pts = np.zeros((1, 3))
    lo, hi = np.quantile(pts, [0.005, 0.995], axis=0) if len(pts) > 20 else (pts.min(0), pts.max(0))
    focal = (lo + hi) / 2
    flat = pts - pts.mean(0)
    flat = flat - np.outer(flat @ up, up)
    ref = np.eye(3)[int(np.argmin(np.abs(up)))]
    long_axis = np.cross(up, np.cross(ref, up))
    if len(pts) > 2:
        _, _, vt = np.linalg.svd(flat[:: max(1, len(flat) // 20000)], full_matrices=False)
        if np.linalg.norm(vt[0] - (vt[0] @ up) * up) > 0.5:
            long_axis = vt[0] - (vt[0] @ up) * up
    long_axis /= np.linalg.norm(long_axis)
    key = np.argmax(np.abs(long_axis) > 1e-9)
    if long_axis[key] < 0:
        long_axis = -long_axis
    across = np.cross(up, long_axis)
    az = np.radians(p.azimuth_deg)
    horiz = np.cos(az) * across + np.sin(az) * long_axis
    el = np.radians(p.elevation_deg)
    direction = np.cos(el) * horiz + np.sin(el) * up
    view_up = up if p.elevation_deg < 89.0 else long_axis
    view_up = np.cross(np.cross(direction, view_up), direction)
    bounds = (lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])
    return focal, direction, view_up / np.linalg.norm(view_up), tuple(float(b) for b in bounds)


@contextmanager
def offscreen_plotter(size: tuple[int, int] = (1000, 700)) -> Iterator[Any]:
    """A white-background ``pyvista.Plotter(off_screen=True)``, closed on exit.

    Parameters
    ----------
    size : (int, int)
        Width and height of the image in pixels.
    """
    backend()
    import pyvista as pv

    pl = pv.Plotter(off_screen=True, window_size=[int(size[0]), int(size[1])])
    pl.set_background("white")  # type: ignore[arg-type]  # pyvista stub types the wrapped method unbound
    try:
        yield pl
    finally:
        pl.close()


def place_camera(pl: Any, points: np.ndarray, up: np.ndarray, preset: str | CameraPreset) -> None:
    """Point ``pl``'s camera at ``points`` from ``preset`` and fit the robust bounds."""
    focal, direction, view_up, bounds = camera_for(points, up, preset=preset)
    radius = max(float(np.linalg.norm(np.subtract(bounds[1::2], bounds[::2]))), 1e-9)
    pl.camera.focal_point = tuple(focal)
    pl.camera.position = tuple(focal + direction * 4 * radius)
    pl.camera.up = tuple(view_up)
    pl.reset_camera(bounds=bounds)
    pl.camera.zoom(1.3)


def screenshot(pl: Any) -> np.ndarray:
    """(H, W, 3) uint8 RGB image of the plotter."""
    img = pl.screenshot(return_img=True)
    return np.ascontiguousarray(np.asarray(img)[..., :3], dtype=np.uint8)


def to_png(image: np.ndarray) -> bytes:
    """PNG bytes of an (H, W, 3) uint8 RGB image."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.asarray(image, dtype=np.uint8)).save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def save_image(image: np.ndarray, path: str | os.PathLike[str]) -> Path:
    """Write ``image`` as PNG to ``path`` atomically."""
    from laiflow.io.atomic import atomic_write

    path = Path(path)
    with atomic_write(path, "wb") as f:
        f.write(to_png(image))
    return path


def show(image: np.ndarray, alt: str | None = None) -> Any:
    """An ``IPython.display.Image`` of ``image`` (a static PNG in the notebook).

    ``alt`` is the image's text for screen readers (kept in the output's metadata; the
    HTML report writes it as the ``<img>``'s ``alt``).
    """
    from IPython.display import Image

    return Image(data=to_png(image), format="png", alt=alt)


def draw_legend(
    image: np.ndarray,
    items: list[tuple[str, tuple[float, float, float]]],
    *,
    corner: str = "upper right",
) -> np.ndarray:
    """A copy of ``image`` with a boxed legend: a colour swatch and black text per item.

    Parameters
    ----------
    image : (H, W, 3) ndarray of uint8
    items : list of (label, (r, g, b) in [0, 1])
    corner : {'upper right', 'upper left', 'lower right', 'lower left'}

    Returns
    -------
    (H, W, 3) ndarray of uint8
    """
    from PIL import Image, ImageDraw, ImageFont

    if not items:
        return image
    h, w = image.shape[:2]
    fs = max(10, round(16 * w / 1000))
    font = ImageFont.load_default(size=fs)
    pad, sw, gap = fs // 2, fs, int(fs * 0.45)
    widths = [font.getbbox(label)[2] for label, _ in items]
    box_w = pad * 3 + sw + max(widths)
    box_h = pad * 2 + len(items) * fs + (len(items) - 1) * gap
    x0 = w - box_w - pad if "right" in corner else pad
    y0 = pad if "upper" in corner else h - box_h - pad
    im = Image.fromarray(np.asarray(image, dtype=np.uint8))
    d = ImageDraw.Draw(im)
    d.rectangle([x0, y0, x0 + box_w, y0 + box_h], fill=(255, 255, 255), outline=(120, 120, 120))
    for k, (label, color) in enumerate(items):
        y = y0 + pad + k * (fs + gap)
        rgb = tuple(round(255 * float(c)) for c in color)
        d.rectangle([x0 + pad, y + 1, x0 + pad + sw, y + fs - 1], fill=rgb, outline=(60, 60, 60))
        d.text((x0 + 2 * pad + sw, y + fs // 2), label, fill=(0, 0, 0), font=font, anchor="lm")
    return np.asarray(im)
