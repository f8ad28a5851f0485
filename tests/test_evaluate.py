"""Leaf-instance matching (laiflow.evaluate.match_instances): one to one, by point IoU."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from laiflow.evaluate import match_instances


def test_a_pair_above_the_threshold_is_never_traded_for_two_below():
    """Truth X (100 points), Y (32); prediction A = 68 points of X + all of Y, B = the other 32 of X.

    IoU(A, X) = 68/132 = 0.52 is the one match at 0.5. A Hungarian assignment on the raw IoU
    prefers A-Y plus B-X (0.32 + 0.32 = 0.64 > 0.52) and so matched nothing.
    """
    pred = np.r_[np.zeros(68, int), np.ones(32, int), np.zeros(32, int)]
    true = np.r_[np.zeros(100, int), np.ones(32, int)]
    m = match_instances(pred, true, threshold=0.5)
    assert [(p, t) for p, t, _ in m.pairs] == [(0, 0)]
    assert m.pairs[0][2] == pytest.approx(68 / 132)
    assert (m.recall, m.precision, m.unmatched_true, m.unmatched_pred) == (0.5, 0.5, [1], [1])


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    n_pred=st.integers(1, 8),
    n_true=st.integers(1, 8),
    threshold=st.sampled_from([0.5, 0.6, 0.8]),
)
def test_above_one_half_the_matches_are_the_pairs_above_the_threshold(seed, n_pred, n_true, threshold):
    """At IoU >= 0.5 matches are unique, so matching is counting pairs (segmentation_real's former rule)."""
    rng = np.random.default_rng(seed)
    true = rng.integers(-1, n_true, 400)
    pred = np.where(rng.random(400) < 0.7, true, rng.integers(-1, n_pred, 400))  # mostly agreeing labels
    m = match_instances(pred, true, threshold=threshold)
    above = set()
    for p in np.unique(pred[pred >= 0]):
        for t in np.unique(true[true >= 0]):
            inter = np.sum((pred == p) & (true == t))
            if inter and inter / np.sum((pred == p) | (true == t)) >= threshold:
                above.add((int(p), int(t)))
    assert {(p, t) for p, t, _ in m.pairs} == above


@pytest.mark.parametrize(
    ("pred", "true", "kw", "match"),
    [
        (np.zeros(3, int), np.zeros(4, int), {}, "pred has 3 rows and true 4; pass one instance id per point"),
        (np.zeros(3, int), np.zeros(3, int), {"threshold": 0.0}, r"threshold must be an IoU in \(0, 1\]"),
    ],
)
def test_bad_arguments_say_what_to_pass(pred, true, kw, match):
    with pytest.raises(ValueError, match=match):
        match_instances(pred, true, **kw)
