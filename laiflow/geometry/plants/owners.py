"""Which plant owns each leaf: the per-leaf majority of the points' plant labels."""

from __future__ import annotations

import numpy as np

__all__ = ["leaf_owners"]


def leaf_owners(leaf_id: np.ndarray, plant_id: np.ndarray) -> dict[int, int]:
    """Most common plant of each leaf's rows (ties: the lower plant id), in one pass.

    Parameters
    ----------
    leaf_id, plant_id : (N,) ndarray of int
        Per-row labels, -1 for none; rows with either label -1 do not vote.

    Returns
    -------
    dict of int to int
        Leaf id to plant id, for every leaf with at least one voting row.
    """
    both = np.flatnonzero((leaf_id >= 0) & (plant_id >= 0))
    if not len(both):
        return {}
    n_pl = int(plant_id[both].max()) + 1
    pairs, votes = np.unique(leaf_id[both].astype(np.int64) * n_pl + plant_id[both], return_counts=True)
    leaf, plant = pairs // n_pl, pairs % n_pl
    best = np.lexsort((plant, -votes, leaf))
    first = best[np.r_[True, leaf[best][1:] != leaf[best][:-1]]]
    return dict(zip(leaf[first].tolist(), plant[first].tolist()))
