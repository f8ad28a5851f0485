"""Colour indices that tell green plant material from soil.

Excess green [1]_ on chromatic coordinates: with
``r, g, b = R, G, B / (R + G + B)``, ``ExG = 2 g - r - b`` (= ``3 g - 1``). It does not
depend on brightness, so shadowed and sunlit leaves score alike; soil scores about 0
or below, green leaves clearly above. :func:`otsu_threshold` splits the two modes [2]_.

References
----------
.. [1] D. M. Woebbecke, G. E. Meyer, K. Von Bargen and D. A. Mortensen, "Color indices
   for weed identification under various soil, residue, and lighting conditions,"
   *Transactions of the ASAE*, vol. 38, no. 1, pp. 259-269, 1995.
.. [2] N. Otsu, "A threshold selection method from gray-level histograms," *IEEE Trans.
   Systems, Man, and Cybernetics*, vol. 9, no. 1, pp. 62-66, 1979.
"""

from __future__ import annotations

import logging

import numpy as np

__all__ = ["excess_green", "otsu_threshold"]

log = logging.getLogger(__name__)


def excess_green(colors: np.ndarray) -> np.ndarray:
    """Excess-green index of each colour.

    Parameters
    ----------
    colors : (N, 3) ndarray of float
        RGB, any non-negative scale (``[0, 1]``, ``[0, 255]``, 16-bit).

    Returns
    -------
    (N,) ndarray of float64 in [-1, 2]
        ``2 g - r - b`` on chromatic coordinates; 0 for black (no chromaticity).

    Examples
    --------
    A green leaf, brown soil and black:

    >>> np.round(excess_green(np.array([[40, 200, 30], [140, 100, 70], [0, 0, 0]])), 3).tolist()
    [1.222, -0.032, 0.0]
    """
    c = np.asarray(colors, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 3:
        raise ValueError(f"colors must be (N, 3), got shape {c.shape}")
    total = c.sum(axis=1)
    out = np.zeros(len(c))
    ok = total > 0
    chrom = c[ok] / total[ok, None]
    out[ok] = 2.0 * chrom[:, 1] - chrom[:, 0] - chrom[:, 2]
    return out


def otsu_threshold(values: np.ndarray, *, bins: int = 256) -> tuple[float, float]:
    """Otsu's threshold of a 1D sample, and how far apart the two classes are.

    Parameters
    ----------
    values : (N,) ndarray of float
    bins : int
        Histogram bins over the sample's range.

    Returns
    -------
    threshold : float
        Values above it form the upper class. Maximises the between-class variance.
    separation : float
        Difference of the two classes' means (0 when the sample is constant).

    Examples
    --------
    >>> t, separation = otsu_threshold(np.r_[np.linspace(-0.1, 0.05, 50), np.linspace(0.3, 0.5, 50)])
    >>> 0.05 <= t < 0.3, round(separation, 3)
    (True, 0.425)
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v)]
    if len(v) == 0 or np.ptp(v) == 0:
        return (float(v[0]) if len(v) else 0.0), 0.0
    hist, edges = np.histogram(v, bins=bins)
    centres = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(hist).astype(float)
    w1 = w0[-1] - w0
    s0 = np.cumsum(hist * centres)
    m0 = s0 / np.maximum(w0, 1)
    m1 = (s0[-1] - s0) / np.maximum(w1, 1)
    between = w0 * w1 * (m0 - m1) ** 2
    between[w1 == 0] = -1
    i = int(np.argmax(between))
    return float(edges[i + 1]), float(m1[i] - m0[i])
