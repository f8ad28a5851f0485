"""Step 7 of segment_leaves: short pieces away from the stem join the one leaf they border."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from laiflow.geometry.segment.leaves import absorb_stubs


def _chain(n_long: int, n_stub: int, *, stub_at: str = "tip", second_leaf: bool = False, ns: float = 0.01):
    """Skeleton nodes along x: a stem node at 0, a leaf of ``n_long`` nodes, a stub of ``n_stub`` nodes.

    The stub continues the leaf beyond its tip (``stub_at='tip'``) or hangs at its base next to
    the stem (``'stem'``). With ``second_leaf``, another leaf also borders the stub.
    Returns the fake skeleton, point labels (one point per node), midribs, node labels, stem mask.
    """
    xs = np.arange(1 + n_long + n_stub + (10 if second_leaf else 0), dtype=float) * ns
    nodes = np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)])
    lab = np.full(len(xs), -1)
    stem = np.zeros(len(xs), bool)
    stem[0] = True
    if stub_at == "tip":
        lab[1 : 1 + n_long] = 0
        lab[1 + n_long : 1 + n_long + n_stub] = 1
    else:
        lab[1 : 1 + n_stub] = 1
        lab[1 + n_stub : 1 + n_stub + n_long] = 0
    if second_leaf:
        lab[1 + n_long + n_stub :] = 2
    edges = np.column_stack([np.arange(len(xs) - 1), np.arange(1, len(xs))])
    sk = SimpleNamespace(nodes=nodes, edges=edges, node_spacing=ns)
    mids = [nodes[lab == k][::-1] for k in range(lab.max() + 1)]
    return sk, lab.copy(), mids, lab.copy(), stem


def test_a_stub_beyond_a_leaf_tip_joins_that_leaf():
    sk, leaf, mids, node_leaf, stem = _chain(20, 4)
    out, new_mid, new_nodes = absorb_stubs(sk, leaf, mids, node_leaf, stem, max_length=6, stem_clearance=3)
    assert set(out[out >= 0].tolist()) == {0}
    assert (new_nodes[1:] == 0).all()
    assert len(new_mid[0]) == 20  # the group keeps its longest midrib


@pytest.mark.parametrize("case", ["long", "near_stem", "two_neighbours", "disabled"])
def test_stubs_that_stay_leaves(case):
    n_stub = 8 if case == "long" else 4
    sk, leaf, mids, node_leaf, stem = _chain(
        20, n_stub, stub_at="stem" if case == "near_stem" else "tip", second_leaf=case == "two_neighbours"
    )
    out, _, _ = absorb_stubs(
        sk, leaf, mids, node_leaf, stem, max_length=0 if case == "disabled" else 6, stem_clearance=3
    )
    assert np.array_equal(out, leaf)


def test_without_a_stem_the_clearance_does_not_apply():
    sk, leaf, mids, node_leaf, stem = _chain(20, 4, stub_at="stem")
    out, _, _ = absorb_stubs(sk, leaf, mids, node_leaf, np.zeros_like(stem), max_length=6, stem_clearance=3)
    assert set(out[out >= 0].tolist()) == {0}


def test_two_stubs_bordering_only_each_other_stay_apart_from_the_rest():
    # a 3-node and a 4-node piece touching each other only: one group, no cycle
    ns = 0.01
    nodes = np.column_stack([np.arange(7) * ns, np.zeros(7), np.zeros(7)])
    lab = np.array([0, 0, 0, 1, 1, 1, 1])
    sk = SimpleNamespace(nodes=nodes, edges=np.column_stack([np.arange(6), np.arange(1, 7)]), node_spacing=ns)
    mids = [nodes[:3], nodes[3:]]
    out, new_mid, _ = absorb_stubs(sk, lab.copy(), mids, lab.copy(), np.zeros(7, bool), max_length=6, stem_clearance=3)
    assert len(set(out.tolist())) == 1 and len(new_mid[int(out[0])]) == 4


def test_a_whole_leaf_with_a_short_midrib_stays_a_leaf():
    # SKF crossed only two nodes of this leaf (its midrib), but it holds ten: not a stub
    sk, leaf, mids, node_leaf, stem = _chain(20, 10)
    mids[1] = mids[1][:2]
    out, _, _ = absorb_stubs(sk, leaf, mids, node_leaf, stem, max_length=6, stem_clearance=3)
    assert np.array_equal(out, leaf)
