"""Skeleton Kalman Filtering (SKF): midribs as smooth trajectories on a skeleton.

Zermas et al. 2017, Section III-B, Eqs. 2-6. Skeleton nodes are treated as
noisy measurements of a point moving along the midrib. The state is
``[x, v]`` (position, velocity; 6-vector) with the constant-acceleration model

    x_k = F x_{k-1} + B u,   F = [[I, I dt], [0, I]],  B = [I dt^2/2; I dt],
    u = alpha (1, 1, 1),     z_k = H x_k,  H = (I | 0),
    Q = [[I dt^4/4, I dt^3/2], [I dt^3/2, I dt^2]],    R = sigma^2 I,

with ``dt = 1``, ``alpha = 0.01`` and ``sigma = 0.1``, in the skeleton's own
node-spacing units (coordinates are divided by ``Skeleton.node_spacing``
before filtering, so the filter is scale free). The state starts at an
endpoint with zero velocity and covariance ``P0 = diag(sigma^2 I, I)``
(position known to the measurement noise, velocity to about one node spacing
per step). The endpoint has a single neighbour, so the first step is taken
unconditionally (with zero velocity there is no prediction to test it
against). Then at every step the candidates are the unvisited neighbours of
the current node; the one nearest the prediction is the measurement and is
accepted while ``||x_pred - z|| < d_threshold`` (Eq. 6); the trajectory ends
at the first disagreement. The paper's filter [1]_ is the standard Kalman
predict-update cycle [2]_.

:func:`laiflow.geometry.segment.leaves.segment_leaves` turns the trajectories into leaves.

References
----------
.. [1] D. Zermas, V. Morellas, D. Mulla and N. Papanikolopoulos, "Estimating the leaf area
   index of crops through the evaluation of 3D models," in *Proc. IEEE/RSJ Int. Conf.
   Intelligent Robots and Systems (IROS)*, 2017, pp. 6155-6162.
.. [2] R. E. Kalman, "A new approach to linear filtering and prediction problems,"
   *Journal of Basic Engineering*, vol. 82, no. 1, pp. 35-45, 1960.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from laiflow.errors import UsageError
from laiflow.geometry.skeleton.level_sets import ENDPOINT, Skeleton

__all__ = ["KalmanModel", "Midrib", "SkfParams", "kalman_model", "skf_midribs"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SkfParams:
    """How an SKF trajectory follows a skeleton (Eqs. 2-6), in node spacings and steps.

    The field defaults are the paper's and the only copy of them: the ``segment.skf``
    stage's parameters default to these.

    Attributes
    ----------
    d_threshold : float
        Largest accepted distance between prediction and measurement (Eq. 6).
    sigma : float
        Measurement noise, ``R = sigma^2 I`` (Eq. 5).
    alpha : float
        Constant acceleration of the motion model (Eq. 2).
    max_skip : int
        Nodes a trajectory may cross without a measurement passing Eq. 6 (a leaf
        crossing it); 0 stops at the first disagreement, as in the paper. Chosen
        on ``tune`` (exp1-6 x seeds 0-4, ``benchmarks/skf_tune.py``): mean
        (recall + precision) / 2 97.33 % for 0, 97.18 % for 1, 96.97 % for 2
        (within 0.5 points: the paper's rule kept; 1 and 2 change exp5/exp6 only).
    """

    d_threshold: float = 1.0
    sigma: float = 0.1
    alpha: float = 0.01
    max_skip: int = 0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.d_threshold) and self.d_threshold > 0):
            raise UsageError(f"d_threshold must be positive (node spacings), got {self.d_threshold}")


@dataclass(frozen=True)
class KalmanModel:
    """Matrices of Eqs. 3-5 (shapes: F (6, 6), B (6, 3), u (3,), H (3, 6), Q (6, 6), R (3, 3), P0 (6, 6))."""

    F: np.ndarray
    B: np.ndarray
    u: np.ndarray
    H: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    P0: np.ndarray

    def predict(self, x: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A-priori state (6,) and covariance (6, 6) of the next step."""
        return self.F @ x + self.B @ self.u, self.F @ P @ self.F.T + self.Q

    def update(self, x: np.ndarray, P: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior state and covariance after measuring position ``z`` (3,)."""
        S = self.H @ P @ self.H.T + self.R
        K = np.linalg.solve(S, self.H @ P).T  # P H^T S^-1 (S and P symmetric)
        x = x + K @ (z - self.H @ x)
        P = (np.eye(6) - K @ self.H) @ P
        return x, P


def kalman_model(*, dt: float = 1.0, alpha: float = SkfParams.alpha, sigma: float = SkfParams.sigma) -> KalmanModel:
    """Build the SKF filter of Eqs. 3-5 (unitless: node spacings and steps).

    Parameters
    ----------
    dt : float
        Time step between nodes.
    alpha : float
        Constant acceleration of the motion model (Eq. 2), node spacings per step squared.
    sigma : float
        Measurement noise, node spacings (R = sigma^2 I).

    Returns
    -------
    KalmanModel

    Examples
    --------
    >>> km = kalman_model()
    >>> km.F.shape, km.H.shape, round(float(km.R[0, 0]), 6)
    ((6, 6), (3, 6), 0.01)
    """
    i3, z3 = np.eye(3), np.zeros((3, 3))
    F = np.block([[i3, i3 * dt], [z3, i3]])
    B = np.vstack([i3 * dt**2 / 2, i3 * dt])
    H = np.hstack([i3, z3])
    Q = np.block([[i3 * dt**4 / 4, i3 * dt**3 / 2], [i3 * dt**3 / 2, i3 * dt**2]])
    R = i3 * sigma**2
    P0 = np.block([[R, z3], [z3, i3]])
    return KalmanModel(F=F, B=B, u=np.full(3, float(alpha)), H=H, Q=Q, R=R, P0=P0)


@dataclass(frozen=True)
class Midrib:
    """One SKF trajectory.

    Attributes
    ----------
    nodes : (K,) ndarray of int64
        Skeleton node indices, from the start endpoint on.
    points : (K, 3) ndarray of float
        Their positions (input unit).
    start : int
        The endpoint it started from.
    residuals : (K,) ndarray of float
        ``||x_pred - z||`` of each accepted node, node-spacing units (0 for the first two,
        NaN for nodes crossed without a measurement).
    """

    nodes: np.ndarray
    points: np.ndarray
    start: int
    residuals: np.ndarray

    @property
    def length(self) -> float:
        """Polyline length (input unit)."""
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())


def _trajectory(
    sk: Skeleton,
    start: int,
    scaled: np.ndarray,
    model: KalmanModel,
    d_threshold: float,
    barrier: np.ndarray,
    max_skip: int = 0,
) -> Midrib:
    path, res = [start], [0.0]
    visited = {start}
    x = np.r_[scaled[start], np.zeros(3)]
    P = model.P0.copy()
    while True:
        cand = [int(c) for c in sk.neighbours(path[-1]) if c not in visited and not barrier[c]]
        if not cand:
            break
        xp, Pp = model.predict(x, P)
        d = np.linalg.norm(scaled[cand] - xp[:3], axis=1)
        j = int(np.argmin(d))
        if len(path) > 1 and d[j] >= d_threshold:
            hop = _coast(sk, cand, xp, Pp, scaled, model, d_threshold, visited, barrier, max_skip)
            if hop is None:
                break
            skipped, z, xp, Pp, dz = hop
            path.extend(skipped)
            res.extend([np.nan] * len(skipped))
            visited.update(skipped)
            x, P = model.update(xp, Pp, scaled[z])
            path.append(z)
            res.append(dz)
            visited.add(z)
            continue
        z = cand[j]
        x, P = model.update(xp, Pp, scaled[z])
        path.append(z)
        res.append(float(d[j]) if len(path) > 2 else 0.0)
        visited.add(z)
    idx = np.asarray(path, dtype=np.int64)
    return Midrib(nodes=idx, points=sk.nodes[idx].copy(), start=int(start), residuals=np.asarray(res))


def _coast(
    sk: Skeleton,
    cand: list[int],
    xp: np.ndarray,
    Pp: np.ndarray,
    scaled: np.ndarray,
    model: KalmanModel,
    d_threshold: float,
    visited: set,
    barrier: np.ndarray,
    max_skip: int,
) -> tuple[list[int], int, np.ndarray, np.ndarray, float] | None:
    """Missed measurement: predict on without an update across up to ``max_skip`` nodes.

    Where another leaf crosses, one level set holds both and its centroid is
    pulled off the midrib, so no neighbour passes Eq. 6. The standard Kalman
    treatment of a missing measurement is to predict again without updating;
    the nodes one hop further are then tested (Eq. 6, same threshold) against
    the prediction one step further. Returns the skipped nodes (the crossing),
    the accepted node, the a-priori state and covariance there and its
    residual, or None (the trajectory ends).
    """
    frontier = list(cand)
    chain_of = {c: [c] for c in cand}
    for _ in range(max_skip):
        xp, Pp = model.predict(xp, Pp)
        nxt: list[int] = []
        for f in frontier:
            for n in sk.neighbours(f).tolist():
                if n in visited or barrier[n] or n in chain_of:
                    continue
                chain_of[n] = chain_of[f] + [n]
                nxt.append(n)
        if not nxt:
            return None
        d = np.linalg.norm(scaled[nxt] - xp[:3], axis=1)
        j = int(np.argmin(d))
        if d[j] < d_threshold:
            z = nxt[j]
            return chain_of[z][:-1], z, xp, Pp, float(d[j])
        frontier = nxt
    return None


def skf_midribs(
    skeleton: Skeleton,
    *,
    params: SkfParams | None = None,
    starts: np.ndarray | None = None,
    barrier: np.ndarray | None = None,
) -> list[Midrib]:
    """Follow the smoothest trajectory from every endpoint (Eqs. 2-6).

    Parameters
    ----------
    skeleton : Skeleton
    params : SkfParams, optional
        The filter and its gate (default: the paper's, ``SkfParams()``).
    starts : (S,) array_like of int, optional
        Start nodes; default every endpoint.
    barrier : (M,) array_like of bool, optional
        Nodes no trajectory may enter (e.g. the stem).

    Returns
    -------
    list of Midrib
        One per start, in the order of ``starts``.

    Examples
    --------
    The skeleton of a straight strip is followed from each endpoint to the other:

    >>> from laiflow.geometry.skeleton.level_sets import build_skeleton
    >>> x, y = np.meshgrid(np.arange(0, 0.3, 0.005), np.arange(0, 0.03, 0.005))
    >>> strip = np.c_[x.ravel(), y.ravel(), 0.2 * x.ravel()]
    >>> sk = build_skeleton(strip, up=np.array([0.0, 0.0, 1.0]), offset=0.0, spacing=0.005)
    >>> [len(m.nodes) == sk.n_nodes for m in skf_midribs(sk)]
    [True, True]
    """
    p = SkfParams() if params is None else params
    m = skeleton.n_nodes
    if starts is None:
        starts = np.flatnonzero(skeleton.kind == ENDPOINT)
    block = np.zeros(m, dtype=bool) if barrier is None else np.asarray(barrier, dtype=bool).reshape(m)
    scale = skeleton.node_spacing if skeleton.node_spacing > 0 else 1.0
    scaled = skeleton.nodes / scale
    model = kalman_model(alpha=p.alpha, sigma=p.sigma)
    return [
        _trajectory(skeleton, int(s), scaled, model, p.d_threshold, block, p.max_skip)
        for s in np.asarray(starts).ravel()
    ]
