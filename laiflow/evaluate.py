"""Compare a run with ground truth: leaf-instance matching, area errors, LAI errors.

Used by the accuracy benchmark, the tests and the report notebook. Truth comes from a
synthetic scene (``laiflow.synth``) or any labelled cloud: per-row leaf ids, and
optionally per-leaf areas.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

__all__ = ["InstanceMatch", "compare_with_truth", "match_instances", "relative_error"]


@dataclass
class InstanceMatch:
    """Matching of predicted to true instances at an IoU threshold.

    ``pairs`` holds (predicted id, true id, IoU) for every match with IoU >= threshold.
    ``n_true`` counts true instances with at least ``min_points`` points in the cloud.
    """

    pairs: list[tuple[int, int, float]]
    n_true: int
    n_pred: int
    threshold: float
    unmatched_true: list[int] = field(default_factory=list)
    unmatched_pred: list[int] = field(default_factory=list)

    @property
    def recall(self) -> float:
        return len(self.pairs) / self.n_true if self.n_true else float("nan")

    @property
    def precision(self) -> float:
        return len(self.pairs) / self.n_pred if self.n_pred else float("nan")


def match_instances(
    pred: np.ndarray,
    true: np.ndarray,
    *,
    threshold: float = 0.5,
    min_points: int = 1,
) -> InstanceMatch:
    """Match predicted instance labels to true ones, one to one, by point IoU.

    Only pairs with IoU >= `threshold` can match; among them the Hungarian
    assignment keeps the matching of largest total IoU. At a threshold of 0.5
    or more every such pair is matched: an instance overlapping one other by
    more than half their union cannot overlap a third that much, so the
    counts are those of counting the pairs above the threshold.

    Parameters
    ----------
    pred, true : (N,) ndarray of int
        Instance id per point, -1 (or any negative) for none.
    threshold : float
        Minimum IoU of a match, in (0, 1].
    min_points : int
        True instances with fewer points are not counted (nothing to find).
    """
    pred = np.asarray(pred).astype(np.int64).reshape(-1)
    true = np.asarray(true).astype(np.int64).reshape(-1)
    if pred.shape != true.shape:
        raise ValueError(f"pred has {len(pred)} rows and true {len(true)}; pass one instance id per point for both")
    if not 0.0 < threshold <= 1.0:
        raise ValueError(f"threshold must be an IoU in (0, 1], got {threshold}")
    t_ids, t_counts = np.unique(true[true >= 0], return_counts=True)
    keep_t = t_ids[t_counts >= min_points]
    t_size = dict(zip(t_ids.tolist(), t_counts.tolist()))
    p_ids, p_counts = np.unique(pred[pred >= 0], return_counts=True)
    p_size = dict(zip(p_ids.tolist(), p_counts.tolist()))
    both = (pred >= 0) & (true >= 0)
    if not len(keep_t) or not len(p_ids):
        return InstanceMatch([], len(keep_t), len(p_ids), threshold, keep_t.tolist(), p_ids.tolist())
    pairs, inter = np.unique(np.stack([pred[both], true[both]], axis=1), axis=0, return_counts=True)
    pi = {v: i for i, v in enumerate(p_ids.tolist())}
    ti = {v: i for i, v in enumerate(keep_t.tolist())}
    iou = np.zeros((len(p_ids), len(keep_t)))
    for (p, t), c in zip(pairs.tolist(), inter.tolist()):
        if t in ti:
            iou[pi[p], ti[t]] = c / (p_size[p] + t_size[t] - c)
    eligible = np.where(iou >= threshold, iou, 0.0)  # a pair below the threshold never displaces one above
    rows, cols = linear_sum_assignment(-eligible)
    matched = [(int(p_ids[r]), int(keep_t[c]), float(iou[r, c])) for r, c in zip(rows, cols) if iou[r, c] >= threshold]
    mt = {m[1] for m in matched}
    mp = {m[0] for m in matched}
    return InstanceMatch(
        matched,
        len(keep_t),
        len(p_ids),
        threshold,
        [int(t) for t in keep_t if t not in mt],
        [int(p) for p in p_ids if p not in mp],
    )


def relative_error(estimate: float | None, truth: float | None) -> float:
    """|estimate − truth| / truth (NaN when either is missing)."""
    if estimate is None or truth is None or not truth:
        return float("nan")
    return abs(float(estimate) - float(truth)) / abs(float(truth))


def compare_with_truth(result: Any, truth: dict[str, Any], labels: dict[str, np.ndarray]) -> dict[str, Any]:
    """Errors of a :class:`~laiflow.result.Result` against a synthetic scene's truth.

    ``labels`` are per-row truth arrays of the cloud file (``leaf_id``, ``plant_id``);
    the result's cloud rows are mapped back through ``cloud.row_index``.
    """
    cloud = result.cloud
    rows = cloud.row_index
    t_leaf = np.asarray(labels["leaf_id"])[rows]
    m = match_instances(cloud.leaf_id, t_leaf, threshold=0.5)
    true_area = {int(l["id"]): float(l["area_m2"]) for l in truth["leaves"]}
    pred_area = {int(l["id"]): l["area_m2"] for l in result.data["leaves"]}
    leaf_rows: list[dict[str, Any]] = []
    for p, t, iou in m.pairs:
        leaf_rows.append(
            {
                "pred": p,
                "true": t,
                "iou": iou,
                "area_m2": pred_area.get(p),
                "true_area_m2": true_area.get(t),
                "error": relative_error(pred_area.get(p), true_area.get(t)),
            }
        )
    errs = np.array([r["error"] for r in leaf_rows if np.isfinite(r["error"])])
    d = result.data
    true_scale = 1.0 / float(truth["scale_units_per_m"]) if truth.get("scale_units_per_m") else None
    return {
        "total_area_error": relative_error(d.get("leaf_area_m2"), truth.get("total_leaf_area_m2")),
        "projected_area_error": relative_error(d.get("projected_leaf_area_m2"), truth.get("projected_leaf_area_m2")),
        "lai_error": relative_error(d.get("lai"), truth.get("lai_ratio")),
        # the LAI per ground area against the plot's (truth["plot"]: its planting grid, gaps included)
        "ground_area_error": relative_error(d.get("ground_area_m2"), (truth.get("plot") or {}).get("ground_area_m2")),
        "lai_ground_error": relative_error(d.get("lai_ground"), (truth.get("plot") or {}).get("lai_ground")),
        "scale_error": relative_error(d.get("scale_m_per_unit"), true_scale),
        "leaf_recall": m.recall,
        "leaf_precision": m.precision,
        "median_leaf_error": float(np.median(errs)) if len(errs) else float("nan"),
        "n_plants": d.get("n_plants"),
        "n_plants_true": len(truth.get("plants", [])),
        "matches": leaf_rows,
        "instance_match": m,
    }
