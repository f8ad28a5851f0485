"""Stems: finding plants on the soil, the skeleton trunk, and plant assignment."""

from __future__ import annotations

import numpy as np
import pytest

from laiflow.errors import UsageError
from laiflow.evaluate import match_instances
from laiflow.geometry.plants.stems import assign_plants, find_stems, stems_in_cluster
from laiflow.geometry.segment.leaves import segment_leaves
from laiflow.geometry.segment.trunk import trunk_nodes
from laiflow.geometry.skeleton.level_sets import build_skeleton
from laiflow.testing.shapes import UP, arch, cylinder, plant, ribbon

SP = 0.005


def _row(seed, bases, spacing=SP, **kw):
    parts, leaves, plants = [], [], []
    for i, b in enumerate(bases):
        p, t = plant(seed * 10 + i, base=b, spacing=spacing, **kw)
        parts.append(p)
        leaves.append(np.where(t >= 0, t + 100 * i, -1))
        plants.append(np.full(len(p), i))
    return np.concatenate(parts), np.concatenate(leaves), np.concatenate(plants)


@pytest.mark.parametrize(
    "seed, bases, spacing",
    [
        (0, [(0.0, 0.0)], 0.005),
        (1, [(0.0, 0.0), (0.2, 0.01), (0.4, -0.01)], 0.005),
        (2, [(0.0, 0.0), (0.18, 0.0), (0.0, 0.56), (0.18, 0.56)], 0.004),
        (3, [(0.0, 0.0), (0.25, 0.0)], 0.009),
    ],
)
def test_find_stems_counts_plants_and_places_bases(seed, bases, spacing):
    p, _, _ = _row(seed, bases, spacing)
    stems = find_stems(p, up=UP, offset=0.0, spacing=spacing)
    assert len(stems) == len(bases)
    got = np.array([s.base[:2] for s in stems])
    for b in bases:
        assert np.min(np.linalg.norm(got - np.asarray(b), axis=1)) < 0.01
    for s in stems:
        assert s.base[2] == pytest.approx(0.0, abs=1e-12)
        assert s.axis @ UP > np.cos(np.deg2rad(5))
        assert s.radius == pytest.approx(0.011, abs=0.006)


def test_hidden_stem_base_gives_the_lowest_point_of_the_column():
    p, _ = plant(5, stem_from=0.12, spacing=SP)
    stems = find_stems(p, up=UP, offset=0.0, spacing=SP)
    assert len(stems) == 1
    assert stems[0].foot[2] == pytest.approx(0.12, abs=0.02)
    assert stems[0].base[2] == pytest.approx(0.0, abs=1e-12)
    assert np.linalg.norm(stems[0].base[:2]) < 0.01


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_leaf_alone_is_no_plant(seed):
    cl = arch([0, 0, 0.05], [1, 0, 0], 0.4, 60, 2.5)  # steep, then hanging back down
    p = ribbon(cl, [0, 1, 0], 0.05, SP, seed)
    assert find_stems(p, up=UP, offset=0.0, spacing=SP) == []


def test_offset_and_tilted_soil_plane():
    p, _ = plant(7, spacing=SP)
    a = 0.4
    rot = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    q = p @ rot.T + [0.0, 0.0, 2.0]
    up = rot @ UP
    stems = find_stems(q, up=up, offset=-2.0 * up[2], spacing=SP)
    assert len(stems) == 1
    assert stems[0].base @ up - 2.0 * up[2] == pytest.approx(0.0, abs=1e-9)
    assert stems[0].axis @ up > np.cos(np.deg2rad(5))


def _row_pipeline(seed, gap):
    p, leaves, plants = _row(seed, [(0.0, 0.0), (gap, 0.0), (2 * gap, 0.0)])
    stems = find_stems(p, up=UP, offset=0.0, spacing=SP)
    assert len(stems) == 3
    sk = build_skeleton(p, up=UP, offset=0.0, spacing=SP, roots=[s.foot for s in stems])
    seg = segment_leaves(p, sk, up=UP, offset=0.0, spacing=SP)
    pid = assign_plants(p, seg.leaf, stems, spacing=SP)
    truth_pid = np.argsort([s.base[0] for s in stems])[plants]  # plant i stands at x = gap * i
    return seg, leaves, pid, truth_pid


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_touching_plants_keep_their_own_leaves(seed):
    # 0.3 m apart with 0.3-0.5 m leaves: leaves of neighbours overlap and touch
    seg, leaves, pid, truth_pid = _row_pipeline(seed, 0.3)
    sc = match_instances(seg.leaf, leaves)
    assert sc.recall >= 0.9 and sc.precision >= 0.85
    right = []
    for lf in np.unique(seg.leaf[seg.leaf >= 0]):
        m = seg.leaf == lf
        assert len(np.unique(pid[m])) == 1  # a leaf is never split between plants
        right.append(np.bincount(truth_pid[m]).argmax() == pid[m][0])
    assert np.mean(right) >= 0.9
    assert (pid[seg.stem] == truth_pid[seg.stem]).mean() > 0.95


@pytest.mark.xfail(
    strict=True,
    reason="known weakness: at 0.2 m in-row spacing leaves crossing a neighbour's "
    "stem or tree are cut; leaf recall falls to ~0.83-0.89",
)
def test_dense_row_leaf_recall():
    rec = [match_instances(_row_pipeline(s, 0.2)[0].leaf, _row_pipeline(s, 0.2)[1]).recall for s in (0, 2)]
    assert min(rec) >= 0.9


def test_trunk_is_the_stem_and_stems_in_cluster():
    p, _ = plant(3, spacing=SP)
    stems = find_stems(p, up=UP, offset=0.0, spacing=SP)
    other = find_stems(p + [1.0, 0.0, 0.0], up=UP, offset=0.0, spacing=SP)
    assert stems_in_cluster(p, stems + other, spacing=SP) == [0]
    sk = build_skeleton(p, up=UP, offset=0.0, spacing=SP, roots=[s.foot for s in stems])
    trunk = trunk_nodes(sk, up=UP)
    z = sk.nodes[trunk][:, 2]
    assert z.min() < 0.03 and z.max() > 0.55
    assert np.linalg.norm(sk.nodes[trunk][:, :2], axis=1).max() < 0.03


def test_bad_parameters_raise():
    p, _ = plant(0, spacing=SP, n_leaves=2)
    with pytest.raises(UsageError):
        find_stems(p, up=UP, offset=0.0, spacing=-1.0)
    with pytest.raises(UsageError):
        assign_plants(p, np.zeros(3), [], spacing=SP)
    assert np.all(assign_plants(p, np.full(len(p), -1), [], spacing=SP) == -1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_short_column_floating_between_plants_is_no_stem(seed):
    rng = np.random.default_rng(seed)
    p, _, _ = _row(seed, [(0.0, 0.0), (0.2, 0.0), (0.4, 0.0)])
    # an upright piece 8 cm long starting 9 cm above the soil (two leaves crossing), between plants
    piece = cylinder(np.array([0.1, 0.12, 0.09]), UP, 0.012, 0.08, SP, rng)
    # and a plant whose stem is hidden up to 19 cm (a column rising 25 cm): a stem
    hidden, _ = plant(seed + 7, base=(0.6, 0.0), spacing=SP, stem_from=0.19)
    pts = np.concatenate([p, piece, hidden])
    stems = find_stems(pts, up=UP, offset=0.0, spacing=SP)
    got = np.array([s.base[:2] for s in stems])
    assert len(stems) == 4, got
    assert np.min(np.linalg.norm(got - [0.1, 0.12], axis=1)) > 0.05
    assert np.min(np.linalg.norm(got - [0.6, 0.0], axis=1)) < 0.01
    # the rule is off with max_foot_rise large: the piece is then a stem
    off = np.array([s.base[:2] for s in find_stems(pts, up=UP, offset=0.0, spacing=SP, max_foot_rise=10.0)])
    assert np.min(np.linalg.norm(off - [0.1, 0.12], axis=1)) < 0.01


@pytest.mark.parametrize("seed", [0, 1])
def test_a_tall_piece_floating_higher_than_it_rises_is_no_stem(seed):
    rng = np.random.default_rng(seed)
    p, _, _ = _row(seed, [(0.0, 0.0), (0.2, 0.0), (0.4, 0.0)])
    # a steep piece of crossing leaves 16 cm above the soil, rising 14 cm (measured on
    # exp5 seed 0 at density 3): taller than a short piece, but it stands higher than it rises
    piece = cylinder(np.array([0.1, 0.12, 0.16]), UP, 0.012, 0.14, SP, rng)
    # a stem hidden up to 19 cm that rises 25 cm above it stays a stem
    hidden, _ = plant(seed + 7, base=(0.6, 0.0), spacing=SP, stem_from=0.19)
    stems = find_stems(np.concatenate([p, piece, hidden]), up=UP, offset=0.0, spacing=SP)
    got = np.array([s.base[:2] for s in stems])
    assert len(stems) == 4, got
    assert np.min(np.linalg.norm(got - [0.1, 0.12], axis=1)) > 0.05
    assert np.min(np.linalg.norm(got - [0.6, 0.0], axis=1)) < 0.01


def test_a_plant_whose_foot_point_is_a_stray_keeps_its_leaves():
    # the point nearest a stem foot can be a stray one off the plant graph (the stem's
    # lowest ring went to the soil): the plant must still reach its own leaves (at density
    # 3 on exp4 seed 2 one plant reached only that point and lost every leaf to its neighbour)
    p, leaves, plants = _row(5, [(0.0, 0.0), (0.2, 0.0)])
    # a leaf of the first plant touching the second's stem: the plants are one graph
    t = np.linspace(0.0, 1.0, 40)[:, None]
    bridge = ribbon(np.array([0.01, 0.0, 0.12]) + t * np.array([0.18, 0.0, 0.02]), [0, 1, 0], 0.03, SP, 3, taper=False)
    p = np.concatenate([p, bridge])
    leaves = np.concatenate([leaves, np.full(len(bridge), 99)])
    plants = np.concatenate([plants, np.zeros(len(bridge), dtype=plants.dtype)])
    stems = find_stems(p, up=UP, offset=0.0, spacing=SP)
    assert len(stems) == 2
    order = np.argsort([s.base[0] for s in stems])
    foot = stems[order[1]].foot
    low = (p[:, 2] < foot[2] + 0.03) & (np.linalg.norm(p[:, :2] - foot[:2], axis=1) < 0.04)
    keep = ~low
    stray = foot.copy()
    pts = np.concatenate([p[keep], stray[None]])
    lab = np.concatenate([leaves[keep], [-1]])
    pid = assign_plants(pts, lab, stems, spacing=SP)
    right = plants[keep][lab[:-1] >= 0] == np.argsort(order)[pid[:-1][lab[:-1] >= 0]]
    assert right.mean() > 0.95


@pytest.mark.parametrize("seed, tilt", [(0, 22.0), (1, 25.0), (2, 28.0)])
def test_trunk_stops_at_the_top_of_the_stem_where_the_top_leaf_leaves_it(seed, tilt):
    # the top leaf leaves the stem's top 20-30 degrees from vertical: within the trunk's tilt
    # limit, so the climb went on up its base (25-60 mm of it labelled stem on synthetic exp1)
    rng = np.random.default_rng(seed)
    top = 0.4
    stem = cylinder(np.zeros(3), UP, 0.01, top, SP, rng)
    a = np.deg2rad(tilt)
    d = np.array([np.sin(a), 0.0, np.cos(a)])
    leaf = ribbon(
        np.array([0.0, 0.0, top]) + np.linspace(0.0, 0.3, 60)[:, None] * d, [0, 1, 0], 0.02, SP, seed, taper=False
    )
    p = np.concatenate([stem, leaf])
    sk = build_skeleton(p, up=UP, offset=0.0, spacing=SP, roots=[[0.0, 0.0, 0.0]])
    trunk = sk.nodes[trunk_nodes(sk, up=UP)]
    along = (trunk[:, :3] - [0.0, 0.0, top]) @ d  # how far up the leaf the trunk climbed
    assert trunk[:, 2].max() > top - 0.03  # the whole stem
    assert along.max() < 0.015, f"trunk climbed {1000 * along.max():.0f} mm up the top leaf"
    before = sk.nodes[trunk_nodes(sk, up=UP, top_offset=0.0)]
    assert ((before - [0.0, 0.0, top]) @ d).max() > along.max() + 0.01  # the rule is what stops it


@pytest.mark.parametrize("seed, piece", [(0, False), (1, False), (2, True)])
def test_a_stem_column_that_runs_on_into_a_slanting_leaf_is_cut_where_it_leaves(seed, piece):
    rng = np.random.default_rng(seed)
    # a stem 14 cm tall; a rolled leaf base (a thin tube) leaves its top 40 degrees off
    # vertical; the stem's sections above it are hidden (here: absent), so the chain of
    # sections runs on up the tube, slab after slab sideways
    stem = cylinder(np.zeros(3), UP, 0.011, 0.14, SP, rng)
    d = np.array([np.sin(np.radians(40)), 0.0, np.cos(np.radians(40))])
    tube = cylinder(np.array([0.0, 0.0, 0.14]), d, 0.008, 0.3, SP, rng)
    parts = [tube, stem]
    if piece:  # and an upright piece of another leaf 4 cm aside, standing 20 cm up: not the stem
        parts.insert(0, cylinder(np.array([-0.04, 0.0, 0.2]), UP, 0.01, 0.14, SP, rng))
    pts = np.concatenate(parts)
    stems = find_stems(pts, up=UP, offset=0.0, spacing=SP)
    assert len(stems) == 1
    assert np.linalg.norm(stems[0].base[:2]) < 0.01
    assert stems[0].axis @ UP > np.cos(np.radians(10))
    assert stems[0].height < 0.2  # the column ends near the top of the stem, not up the leaf


@pytest.mark.xfail(
    strict=True,
    reason="known weakness: the trunk climbs an upright top leaf (exp1 seed 13: 80 mm "
    "above the stem top, the leaf loses 24 % of its points to the stem); node direction, width and "
    "offset do not tell it from the stem, and a 'hollow section' test separated them too weakly",
)
def test_the_trunk_stops_at_the_stem_top_under_an_upright_top_leaf():
    import laiflow
    from laiflow.synth import make_scene

    sc = make_scene(layout="exp1", seed=13, transform=False)
    res = laiflow.run(
        sc.cloud.input_points, "laiflow", plant_height=float(sc.truth["tallest_plant_height_m"]), progress=False
    )
    truth_leaf = np.asarray(sc.labels["leaf_id"])[np.asarray(res.cloud.row_index)]
    stem = np.asarray(res.cloud.cls) == 1
    lost = [np.mean(stem[truth_leaf == k]) for k in np.unique(truth_leaf[truth_leaf >= 0])]
    assert max(lost) < 0.1


def _chains_by_full_scan(sections, link):
    """The linking rule of ``chain_sections``, comparing every section with every one two slabs below."""
    by_level = {}
    for i, s in enumerate(sections):
        by_level.setdefault(s[0], []).append(i)
    chain_of, chains = [-1] * len(sections), []
    for lv in sorted(by_level):
        for i in by_level[lv]:
            best, bd = -1, link
            for j in by_level.get(lv - 1, []) + by_level.get(lv - 2, []):
                d = float(np.linalg.norm(sections[i][1] - sections[j][1]))
                if d <= bd and chains[chain_of[j]][-1] is sections[j]:
                    best, bd = j, d
            if best >= 0:
                chain_of[i] = chain_of[best]
                chains[chain_of[i]].append(sections[i])
            else:
                chain_of[i] = len(chains)
                chains.append([sections[i]])
    return chains


def _crowded_sections(seed, n_levels, per_level, *, extent=1.0, link=0.03):
    """Random sections: columns that wander up the slabs, pieces that appear and vanish, exact ties."""
    rng = np.random.default_rng(seed)
    cols = rng.uniform(0, extent, (per_level // 2, 2))
    out = []
    for lv in range(n_levels):
        cols = cols + rng.normal(0, 0.3 * link, cols.shape)
        pieces = rng.uniform(0, extent, (per_level - len(cols), 2))
        pts = np.concatenate([cols[rng.random(len(cols)) > 0.1], pieces])
        if lv % 3 == 0 and len(pts) > 1:  # a section exactly between two below: equal distances
            pts[0] = np.round(pts[0], 2)
        for c in pts:
            out.append((lv, c, 0.005, 0.01 * lv))
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_chained_sections_are_those_of_the_full_scan(seed):
    from laiflow.geometry.plants.stems import chain_sections

    secs = _crowded_sections(seed, 12, 120, extent=0.6)
    got, want = chain_sections(secs, link=0.03), _chains_by_full_scan(secs, 0.03)
    assert [[id(s) for s in ch] for ch in got] == [[id(s) for s in ch] for ch in want]


def test_chaining_a_field_of_sections_grows_with_its_size_not_its_square():
    """A field holds thousands of sections per slab: comparing all pairs took minutes (30 plots: 83 s)."""
    import time

    from laiflow.geometry.plants.stems import chain_sections

    secs = _crowded_sections(3, 20, 1500, extent=15.0)
    t = time.process_time()  # CPU seconds: other processes on a busy machine do not count
    chains = chain_sections(secs, link=0.03)
    assert time.process_time() - t < 5.0  # ~0.3 s here; the full scan: 20 x 1500 x 3000 distances
    assert sum(len(c) for c in chains) == len(secs)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_column_followed_down_near_it_is_the_one_followed_over_the_whole_slab(seed):
    from laiflow.geometry.plants.stems import Slabs, extend_down

    rng = np.random.default_rng(seed)
    n = 60_000
    xy = rng.uniform(0, 3.0, (n, 2))
    col = rng.uniform(0.5, 2.5, 2)
    h = rng.uniform(0, 0.4, n)
    ring = rng.random(n) < 0.05  # a stem column among clutter
    xy[ring] = col + rng.normal(0, 0.004, (ring.sum(), 2))
    level = np.floor(h / 0.015).astype(np.int64)
    low = h < 0.4
    top = int(level.max())
    chain = [(top, xy[ring & (level == top)].mean(axis=0), 0.006, 0.39)]
    a = extend_down(chain, xy, h, Slabs(level, low))
    b = extend_down(chain, xy, h, Slabs(level, low, xy))
    assert len(a) == len(b) > 10
    for x, y in zip(a, b):
        assert x[0] == y[0] and np.array_equal(x[1], y[1]) and x[2] == y[2] and x[3] == y[3]


def test_the_skeleton_stage_skeletonises_each_cluster_alone():
    """Cluster rows after the soil and noise rows were cut at the wrong places, so the skeleton of
    the first cluster held the next ones too (a 30-plot field: one skeleton of 1.2 M points and
    180 stems, thinned to a coarse one: 525 leaves found of 1308, area -20 %)."""
    from laiflow.cloud import Cloud
    from laiflow.flow.data import FlowData

    rng = np.random.default_rng(0)
    cl = rng.integers(-1, 4, 500)
    cl[:300] = -1  # far more rows of no cluster than of any cluster
    groups = FlowData(cloud=Cloud(points=np.zeros((500, 3))), clusters=cl).cluster_rows()
    assert [len(g) for g in groups] == [int((cl == c).sum()) for c in range(4)]
    for c, g in enumerate(groups):
        assert (cl[g] == c).all() and np.array_equal(g, np.sort(g))


def test_stems_under_heavy_depth_noise_are_all_found():
    # today's generator, two plants, depth noise x2.5 (5 mm): the slab clusters of both stems are
    # wider than 6 cm (noise and leaf bases), so neither was found before their cores were tested
    from laiflow.geometry._core.spacing import point_spacing
    from laiflow.synth import make_scene

    sc = make_scene(layout="exp2", seed=0, noise=0.005)
    t, cls = sc.truth, sc.labels["cls"]
    k = float(t["scale_units_per_m"])
    tr = np.asarray(t["transform"])
    plants = sc.cloud.points[(cls == 1) | (cls == 2)] / k
    spacing = point_spacing(sc.cloud.points[cls != 3] / k)  # the pipeline's: the whole cloud's
    up, off = np.asarray(t["ground_plane"]["normal"]), float(t["ground_plane"]["offset"]) / k
    stems = find_stems(plants, up=up, offset=off, spacing=spacing)
    truth = np.array([(tr[:3, :3] @ p["base_m"] + tr[:3, 3]) / k for p in t["plants"]])
    got = np.array([s.base for s in stems]).reshape(-1, 3)
    assert len(got) == 2
    assert np.linalg.norm(truth[:, None] - got[None], axis=2).min(axis=1).max() < 0.03


def test_a_rejected_column_on_the_soil_is_reported_with_where_and_why():
    from laiflow.geometry.plants.stems import RejectedColumn

    rng = np.random.default_rng(3)
    p, _, _ = _row(3, [(0.0, 0.0), (0.3, 0.0)])
    # a column standing on the soil tilted 45 degrees (a lodged stem, or a leaf resting on the soil)
    tilted = cylinder(np.array([0.6, 0.3, 0.0]), [1.0, 0.0, 1.0], 0.012, 0.3, SP, rng)
    rejected: list[RejectedColumn] = []
    stems = find_stems(np.concatenate([p, tilted]), up=UP, offset=0.0, spacing=SP, rejected=rejected)
    assert len(stems) == 2
    assert len(rejected) == 1
    assert np.linalg.norm(rejected[0].base[:2] - [0.6, 0.3]) < 0.03
    assert rejected[0].why.startswith("tilted 4")
    # the upright stems kept are not reported
    assert find_stems(p, up=UP, offset=0.0, spacing=SP, rejected=(r := [])) and r == []


def _thick_stem_with_leaf_bases(rng, spacing=0.004, noise=0.003):
    """A 1.2 cm stem 30 cm tall, three 6 cm wide leaves leaving it at 35 deg from 7, 12 and 17 cm,
    every point moved by 3 mm of depth noise (a sparse, thick phone scan)."""
    a, z = np.meshgrid(np.arange(0, 2 * np.pi, spacing / 0.012), np.arange(0.0, 0.30, spacing))
    parts = [np.c_[0.012 * np.cos(a.ravel()), 0.012 * np.sin(a.ravel()), z.ravel()]]
    for z0, az in [(0.07, 0.0), (0.12, np.pi), (0.17, 0.5)]:
        s, w = (g.ravel() for g in np.meshgrid(np.arange(0, 0.25, spacing), np.arange(-0.03, 0.03, spacing)))
        d, t = np.array([np.cos(az), np.sin(az)]), np.radians(35.0)
        x0, y0 = 0.012 * d
        parts.append(
            np.c_[x0 + s * np.cos(t) * d[0] - w * d[1], y0 + s * np.cos(t) * d[1] + w * d[0], z0 + s * np.sin(t)]
        )
    pts = np.vstack(parts)
    return pts + rng.normal(0.0, noise, pts.shape)


def test_a_stem_whose_first_link_stops_at_a_leaf_base_is_measured_to_its_top():
    # the chain linked first from the foot ends at the first leaf base (7 cm): a later chain from
    # the same foot climbs the whole stem, and raises the stem's top (foot unchanged)
    rng = np.random.default_rng(0)
    pts = _thick_stem_with_leaf_bases(rng)
    stems = find_stems(pts, up=UP, offset=0.0, spacing=0.004)
    assert len(stems) == 1
    assert np.linalg.norm(stems[0].base[:2]) < 0.01
    assert stems[0].height > 0.25, stems[0].height


def test_a_hanging_leaf_tip_beside_a_single_stem_is_no_second_plant():
    # an arching leaf's tip hanging down to 7 cm above the soil, 25 cm from the stem (its blade
    # rising back at 50 deg; 4-5 cm of upright column, as on the phone scans) is a short column:
    # it rises less than its foot stands above the stem's, so it is no stem (and the stem, taller
    # than the tip's foot, is not taken for a pot's wall below it)
    rng = np.random.default_rng(1)
    sp = 0.004
    pts = _thick_stem_with_leaf_bases(rng, spacing=sp)
    w, z = (g.ravel() for g in np.meshgrid(np.arange(-0.01, 0.01, sp), np.arange(0.07, 0.12, sp)))
    tip = np.c_[np.full(len(w), 0.25), w, z]
    s, w2 = (g.ravel() for g in np.meshgrid(np.arange(0, 0.2, sp), np.arange(-0.015, 0.015, sp)))
    blade = np.c_[0.25 - s * np.cos(np.radians(50.0)), w2, 0.12 + s * np.sin(np.radians(50.0))]
    leaf = np.vstack([tip, blade])
    pts = np.vstack([pts, leaf + rng.normal(0.0, 0.003, leaf.shape)])
    stems = find_stems(pts, up=UP, offset=0.0, spacing=sp)
    assert len(stems) == 1, [s.base for s in stems]
    assert np.linalg.norm(stems[0].base[:2]) < 0.01


def test_two_stems_one_hidden_at_its_base_are_both_kept():
    # with two columns the lower foot is the soil's level: a stem hidden up to 6 cm that rises
    # 24 cm above it is a stem all the same
    rng = np.random.default_rng(2)
    a, z = np.meshgrid(np.arange(0, 2 * np.pi, SP / 0.01), np.arange(0.0, 0.30, SP))
    ring = np.c_[0.01 * np.cos(a.ravel()), 0.01 * np.sin(a.ravel()), z.ravel()]
    pts = np.vstack([ring, ring[ring[:, 2] >= 0.06] + [0.3, 0.0, 0.0]])
    pts = pts + rng.normal(0.0, 0.001, pts.shape)
    stems = find_stems(pts, up=UP, offset=0.0, spacing=SP)
    assert len(stems) == 2, [s.base for s in stems]
