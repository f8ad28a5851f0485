"""A potted plant without visible ground, and a stem whose lowest sections hide among its leaf bases (issue 28).

Label3DMaize's multi-view plants stand in pots whose soil the RANSAC stage does not take for
ground (too small a disc); on 7 of 12 the plant came out without a stem. Two failures, each
reproduced here on geometry with a known answer:

* the skeleton's first level sets from the stem foot are rings spreading over the pot's
  soil, whose centroids stay at the foot: the trunk climb read their steps as tilted and
  stopped before the stem rose (:func:`laiflow.geometry.segment.trunk.trunk_nodes`);
* a short tilted column beside the stem (a leaf base, a clod) started its chain lower than
  the stem's own, whose lowest sections were too wide with its leaf bases, and the stem
  yielded to it (:func:`laiflow.geometry.plants.stems.find_stems`).
"""

from __future__ import annotations

import numpy as np

from laiflow.geometry.plants.stems import find_stems
from laiflow.geometry.segment.leaves import segment_leaves
from laiflow.geometry.segment.trunk import trunk_nodes
from laiflow.geometry.skeleton.level_sets import build_skeleton

SP = 0.003  # m, sampling
UP = np.array([0.0, 0.0, 1.0])


def _stem(height=0.3, r=0.01, x0=0.0):
    a, z = np.meshgrid(np.arange(0, 2 * np.pi, SP / r), np.arange(0, height, SP))
    return np.c_[x0 + r * np.cos(a.ravel()), r * np.sin(a.ravel()), z.ravel()]


def _pot_soil(radius=0.08, centre=0.03, r_stem=0.01):
    """The soil disc of a pot, whose centre lies ``centre`` off the stem foot (plants rarely stand mid-pot)."""
    x, y = np.meshgrid(np.arange(-radius, radius, SP) + centre, np.arange(-radius, radius, SP))
    keep = (np.hypot(x, y) > r_stem) & (np.hypot(x - centre, y) < radius)
    return np.c_[x[keep], y[keep], np.zeros(keep.sum())]


def _leaf(z0=0.2, length=0.3, width=0.05):
    """A blade leaving the stem at ``z0`` towards +x, rising gently."""
    x, y = np.meshgrid(np.arange(0.012, length, SP), np.arange(-width / 2, width / 2, SP))
    return np.c_[x.ravel(), y.ravel(), z0 + 0.3 * x.ravel()]


def test_the_trunk_climbs_from_a_foot_on_a_pot_soil_not_labelled_ground():
    stem, soil, leaf = _stem(), _pot_soil(), _leaf()
    pts = np.vstack([stem, soil, leaf])
    sk = build_skeleton(pts, up=UP, offset=0.0, spacing=SP, roots=np.array([[0.0, 0.0, 0.0]]))
    trunk = trunk_nodes(sk, up=UP, min_rise=4 * sk.node_spacing)
    # the soil's rings at the foot point nowhere: the climb passes them and goes up the stem
    assert trunk.any()
    assert float(sk.nodes[trunk][:, 2].max()) > 0.15
    seg = segment_leaves(pts, sk, up=UP, offset=0.0, spacing=SP)
    on_stem = seg.stem[: len(stem)]
    assert on_stem.mean() > 0.5, f"only {on_stem.mean():.2f} of the stem's points labelled stem"


class _Chain:
    """A skeleton as a chain of nodes (what :func:`trunk_nodes` reads), with side branches."""

    def __init__(self, nodes, radius, edges, bin_width):
        self.nodes, self.node_radius = np.asarray(nodes, float), np.asarray(radius, float)
        self.root_nodes, self.bin_width = np.array([0]), bin_width
        self._nb = {i: [] for i in range(len(self.nodes))}
        for a, b in edges:
            self._nb[a].append(b)
            self._nb[b].append(a)

    @property
    def n_nodes(self):
        return len(self.nodes)

    def neighbours(self, node):
        return np.array(self._nb[node], dtype=np.int64)


def test_the_trunk_climbs_past_the_rings_of_a_soil_disc_at_its_foot():
    """The node sequence of Label3DMaize nk-v6's foot (metres): rings that barely move, then the stem.

    The soil disc's level sets around the foot are rings whose centroids wobble by a
    millimetre or two (steps 31-32 deg from up: the climb stopped at the root), the stem's
    own node separates 3 cm higher; a disc node leads off sideways.
    """
    rings = [(0.0, 0.0, 0.011), (0.001, -0.001, 0.013), (-0.003, 0.0, 0.016), (-0.003, -0.003, 0.017)]
    stem = [(-0.012, -0.009, 0.05 + 0.011 * k) for k in range(20)]
    nodes = rings + stem + [(0.04, 0.0, 0.018)]
    radius = [0.0136, 0.0236, 0.0348, 0.0447] + [0.012] * len(stem) + [0.05]
    n = len(nodes)
    edges = [(i, i + 1) for i in range(n - 2)] + [(3, n - 1)]
    sk = _Chain(nodes, radius, edges, bin_width=0.0098)
    trunk = trunk_nodes(sk, up=UP, min_rise=4 * 0.011)
    assert trunk[:4].all() and trunk[4:16].all(), "the climb stopped in the rings at the foot"
    assert float(sk.nodes[trunk][:, 2].max()) > 0.2
    assert not trunk[n - 1]  # the disc node off to the side is no trunk


def test_the_trunk_on_bare_soil_still_starts_at_the_foot():
    """Without the disc (soil labelled ground, as on the tune scenes), the climb is as before."""
    stem, leaf = _stem(), _leaf()
    pts = np.vstack([stem, leaf])
    sk = build_skeleton(pts, up=UP, offset=0.0, spacing=SP, roots=np.array([[0.0, 0.0, 0.0]]))
    trunk = trunk_nodes(sk, up=UP, min_rise=4 * sk.node_spacing)
    assert float(sk.nodes[trunk][:, 2].max()) > 0.15


def _fin(z1=0.04, reach=0.06):
    """A leaf base leaving the stem's lowest 4 cm towards -x: the stem's sections there are too wide."""
    x, z = np.meshgrid(np.arange(-reach, -0.011, SP), np.arange(0.0, z1, SP))
    return np.c_[x.ravel(), np.zeros(x.size), z.ravel()]


def _tilted_column(x0=0.03, rise=0.075, tilt_deg=25.0, r=0.006):
    """A short column standing beside the stem, leaning away from it (a leaf base, a clod)."""
    a, z = np.meshgrid(np.arange(0, 2 * np.pi, SP / r), np.arange(0, rise, SP))
    a, z = a.ravel(), z.ravel()
    return np.c_[x0 + z * np.tan(np.deg2rad(tilt_deg)) + r * np.cos(a), r * np.sin(a), z]


def test_a_stem_hidden_low_by_its_leaf_bases_wins_over_a_short_column_beside_it():
    pts = np.vstack([_stem(), _fin(), _tilted_column()])
    stems = find_stems(pts, up=UP, offset=0.0, spacing=SP)
    assert len(stems) == 1
    foot = stems[0].foot
    assert np.hypot(foot[0], foot[1]) < 0.01, f"foot at {np.round(foot, 3)}: the column beside the stem"
    assert stems[0].height > 0.2


def test_a_tall_stem_found_from_above_does_not_replace_itself_continued_down():
    """The same stem chained twice (from its foot, and from higher up and continued down) stays one stem."""
    pts = np.vstack([_stem(), _fin()])
    stems = find_stems(pts, up=UP, offset=0.0, spacing=SP)
    assert len(stems) == 1
    assert np.hypot(*stems[0].foot[:2]) < 0.01
