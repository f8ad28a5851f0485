"""Point normals of a leaf, consistently oriented, and a local footprint test.

Pure numpy/scipy (no open3d): open3d's ``orient_normals_consistent_tangent_plane``
runs a 3D Delaunay triangulation that fails on exactly planar input (a flat leaf).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree
from scipy.spatial import cKDTree

__all__ = ["inside_footprint", "orient_normals", "pca_normals"]


def pca_normals(points: np.ndarray, *, k: int = 20, tree: cKDTree | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Unoriented normals from the covariance of each point's ``k`` nearest neighbours.

    Parameters
    ----------
    points : (N, 3) ndarray of float, metres
    k : int
        Neighbourhood size, the point itself included; it should span more than the
        leaf's thickness (noise along the normal) for the normal to be the sheet's.
    tree : cKDTree, optional
        A tree built on ``points`` (built when omitted).

    Returns
    -------
    normals : (N, 3) ndarray of float
        Unit vectors, sign arbitrary.
    neighbours : (N, k) ndarray of int
        The neighbourhoods used (first column: the point itself).
    """
    pts = np.asarray(points, dtype=float)
    k = int(min(max(k, 3), len(pts)))
    tree = cKDTree(pts) if tree is None else tree
    _, idx = tree.query(pts, k=k, workers=-1)
    nb = pts[idx]
    centred = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", centred, centred)
    _, vecs = np.linalg.eigh(cov)
    return vecs[:, :, 0].copy(), idx


def orient_normals(normals: np.ndarray, neighbours: np.ndarray, *, reference: np.ndarray | None = None) -> np.ndarray:
    """Flip normals so that neighbours agree (Hoppe et al. 1992, minimum spanning tree).

    The k-nearest-neighbour graph is weighted by ``1 - |n_i . n_j|``; signs are
    propagated along its minimum spanning tree, so the flips happen where the normal
    field is smoothest. With ``reference``, each connected piece is then turned so
    that most of its normals agree with it; without, a piece keeps the (arbitrary
    but consistent) side the propagation gave it.

    Parameters
    ----------
    normals : (N, 3) ndarray of float
        Unit normals, any signs.
    neighbours : (N, k) ndarray of int
        Neighbour indices per point (column 0 may be the point itself).
    reference : (3,) ndarray of float, optional
        Preferred side, e.g. the up direction or the viewing direction.

    Returns
    -------
    (N, 3) ndarray of float
        The same normals with consistent signs (the input is not modified).
    """
    nrm = np.asarray(normals, dtype=float)
    n = len(nrm)
    if n < 2:
        return nrm.copy()
    rows = np.repeat(np.arange(n), neighbours.shape[1])
    cols = np.asarray(neighbours).ravel()
    off = rows != cols
    rows, cols = rows[off], cols[off]
    weight = 1.0 - np.abs(np.einsum("ij,ij->i", nrm[rows], nrm[cols])) + 1e-9
    graph = coo_matrix((weight, (rows, cols)), shape=(n, n)).tocsr()
    graph = graph.maximum(graph.T)
    tree = minimum_spanning_tree(graph).tocoo()
    n_comp, label = connected_components(tree, directed=False)
    first = np.unique(label, return_index=True)[1]
    # One BFS from a virtual root joined to the first point of every piece.
    r = np.concatenate([tree.row, np.full(n_comp, n)])
    c = np.concatenate([tree.col, first])
    w = np.concatenate([tree.data, np.ones(n_comp)])
    forest = coo_matrix((w, (r, c)), shape=(n + 1, n + 1)).tocsr()
    _, pred = breadth_first_order(forest, n, directed=False, return_predecessors=True)
    parent = pred[:n].copy()
    parent[first] = first
    sign = np.sign(np.einsum("ij,ij->i", nrm, nrm[parent]))
    sign[sign == 0] = 1.0
    # Pointer jumping: product of the relative signs along the path to the piece's root.
    anc = parent
    while not np.all(anc[anc] == anc):
        sign = sign * sign[anc]
        anc = anc[anc]
    out = nrm * sign[:, None]
    if reference is None:
        return out
    sums = np.zeros((n_comp, 3))
    np.add.at(sums, label, out)
    agree = np.sign(sums @ np.asarray(reference, dtype=float))
    agree[agree == 0] = 1.0
    return out * agree[label][:, None]


def inside_footprint(
    query: np.ndarray,
    normals: np.ndarray,
    points: np.ndarray,
    *,
    k: int = 16,
    tree: cKDTree | None = None,
    max_gap_deg: float = 180.0,
) -> np.ndarray:
    """Whether each query lies inside the local hull of its ``k`` nearest points.

    The neighbours are projected on the plane normal to ``normals``; a query is inside
    when no angular gap between neighbours, seen from it, reaches ``max_gap_deg``
    (180 degrees = inside their convex hull). Beyond a leaf's outline every neighbour
    lies on one side, so this cuts a mesh back to the sampled sheet.

    Parameters
    ----------
    query : (M, 3) ndarray of float, metres
    normals : (M, 3) ndarray of float
        Unit normal of the sheet at each query.
    points : (N, 3) ndarray of float, metres
    k : int
        Neighbours considered.
    tree : cKDTree, optional
        A tree on ``points``.
    max_gap_deg : float
        Largest angular gap, degrees.

    Returns
    -------
    (M,) ndarray of bool
    """
    q = np.asarray(query, dtype=float)
    if len(q) == 0:
        return np.zeros(0, dtype=bool)
    tree = cKDTree(points) if tree is None else tree
    k = int(min(max(k, 3), tree.n))
    _, idx = tree.query(q, k=k, workers=-1)
    d = np.asarray(points)[idx] - q[:, None, :]
    nrm = np.asarray(normals, dtype=float)
    helper = np.where(np.abs(nrm[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(nrm, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(nrm, e1)
    ang = np.sort(np.arctan2(np.einsum("mkj,mj->mk", d, e2), np.einsum("mkj,mj->mk", d, e1)), axis=1)
    gaps = np.diff(np.concatenate([ang, ang[:, :1] + 2.0 * np.pi], axis=1), axis=1)
    return gaps.max(axis=1) < np.radians(max_gap_deg)
