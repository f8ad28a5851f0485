"""``plants.*`` stages: find each plant's stem base and give every leaf to one plant."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

from laiflow.cloud import PointClass
from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData, GroundPlane, Plant, Pot
from laiflow.geometry._core.thinning import GRAPH_POINTS, per_plant_budget
from laiflow.geometry.plants.owners import leaf_owners
from laiflow.geometry.plants.pieces import MIN_LEAF_SHARE, surrounds
from laiflow.stages.base import Stage, StageParams, param

if TYPE_CHECKING:  # pragma: no cover
    from laiflow.geometry.plants.stems import Stem


#: Least rise of the lowest stem foot over the base plane, in point spacings, for the pieces
#: found below it to be a pot's wall and bottom (not a stem foot a little above rough soil;
#: docs/method.md, Plants).
POT_DEPTH_SPACINGS = 10.0
#: A plant reaches the soil: one whose lowest point stands more than this above it (metres;
#: find_stems' max_foot_rise, 4 cm: stems stand on the soil) is a piece of another plant (the
#: drooping tip of a lowest leaf, found as a stem column in mid-air), not a plant.
FLOAT_M = 0.04


log = logging.getLogger(__name__)


class Stems(Stage):
    """Stem bases on the soil; each leaf goes whole to the plant its base connects to."""

    name = "plants.stems"
    version = "1.6"
    summary = "plants: stem bases on the soil, and each leaf given whole to the plant whose stem it attaches to"
    requires = ("cloud", "scale", "leaves")
    provides = ("plants",)

    class Params(StageParams):
        max_points: int | None = param(
            GRAPH_POINTS,
            "point budget per stem of the plant graph, past which it is built on a voxel thinning (null: all)",
            ge=1000,
        )
        below_foot_spacing: float | None = param(
            3.0,
            "depth below the lowest stem foot, in point spacings, past which a leaf-like piece is ground (null: off)",
            unit="spacing",
            ge=0,
        )

        leaf_heading: bool = param(
            True,
            "give a leaf with a midrib to the stem its base end heads back to (false: the graph vote only)",
        )

        min_leaf_share: float | None = param(
            MIN_LEAF_SHARE,
            "least points of a leaf over its plant's median leaf; smaller pieces join what they touch (null: off)",
            ge=0,
            le=1,
        )

    params: Params

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry.plants.stems import assign_plants

        cloud = data.cloud
        stems = data.scene_stems()
        if not stems:
            ctx.warn(
                "no stem base found; every leaf is given to one plant (pass --up if the cloud's up axis is not the "
                "soil's normal, or --flow measure with a plant column for plants the stems do not show)",
                code="no_stems",
            )
        self._warn_rejected(data, ctx)
        # "below" means what it says with a known up (the soil's normal, or --up); with up assumed or
        # estimated, a piece below the foot is the pot only if it also surrounds the foot (below)
        up_known = data.up is not None or (data.ground is not None and data.ground.found)
        if stems and self.params.below_foot_spacing is not None:
            self._drop_below_feet(data, stems, ctx, float(self.params.below_foot_spacing), surround=not up_known)
        rows = np.flatnonzero((cloud.cls == PointClass.LEAF) | (cloud.cls == PointClass.STEM))
        if stems and len(rows):
            plant = assign_plants(
                data.metric(rows),
                cloud.leaf_id[rows],
                stems,
                spacing=data.spacing_m,
                max_points=per_plant_budget(self.params.max_points, len(stems)),
            )
        else:
            plant = np.zeros(len(rows), dtype=np.int32)
        cloud.plant_id[rows] = plant
        if stems and len(rows) and self.params.leaf_heading:
            self._leaves_to_stems_behind_bases(data, stems)
        data.plants = {}
        if stems:
            for i, s in enumerate(stems):
                data.plants[i] = Plant(id=i, base_m=np.asarray(s.base, float))
        elif len(rows):
            pts = data.metric(rows)
            data.plants[0] = Plant(id=0, base_m=pts[np.argmin(data.heights_m(rows))])
        owner = leaf_owners(cloud.leaf_id, cloud.plant_id)
        if self.params.min_leaf_share is not None and len(rows):
            owner = self._absorb_small_pieces(data, rows, owner, float(self.params.min_leaf_share), ctx)
        for leaf in data.leaves.values():
            leaf.plant_id = int(owner.get(leaf.id, -1))
        if len(data.plants) >= 2 and data.ground is not None and data.ground.found and len(rows):
            self._join_floating_plants(data, rows, ctx)
        # Plants that received nothing are not plants (a stem-like clutter column).
        used = {l.plant_id for l in data.leaves.values()}
        data.plants = {k: v for k, v in data.plants.items() if k in used or not data.leaves}
        return data

    @staticmethod
    def _leaves_to_stems_behind_bases(data: FlowData, stems: list[Stem]) -> None:
        """Every leaf with a midrib goes whole to the stem its base end heads back to (stem_behind_base).

        The graph vote of assign_plants gives a leaf to the stem nearest along the surface to its
        base, which in a dense row is often a neighbour's: the leaf's base was cut off with the
        stem, or a crossing leaf links its base to the neighbour first (docs/method.md, Plants).
        """
        from laiflow.geometry.plants.stems import stem_behind_base

        up = data.up_vector()
        to = {
            lid: stem_behind_base(leaf.midrib_m, stems, up=up)
            for lid, leaf in data.leaves.items()
            if leaf.midrib_m is not None and len(leaf.midrib_m) >= 2
        }
        if not to:
            return
        ids = data.cloud.leaf_id
        lut = np.full(max(int(ids.max()), max(to)) + 2, -1, dtype=np.int64)  # index -1: no leaf
        for lid, st in to.items():
            lut[lid] = st
        new = lut[ids]
        hit = new >= 0
        data.cloud.plant_id[hit] = new[hit]

    @staticmethod
    def _warn_rejected(data: FlowData, ctx: RunContext) -> None:
        """One warning naming where (x, y) and why each stem-like column standing on the soil was rejected."""
        rej = data.rejected_stems
        if not rej:
            return
        shown = "; ".join(f"({r.base[0]:.3f}, {r.base[1]:.3f}) m: {r.why}" for r in rej[:5])
        more = f"; and {len(rej) - 5} more" if len(rej) > 5 else ""
        ctx.warn(
            f"{len(rej)} stem-like column(s) standing on the soil were not taken for plants, at {shown}{more}. "
            "If one is a plant, its leaves went to a neighbour: check --up (stems are searched along it) and look "
            "at segmented.ply",
            code="stem_rejected",
        )

    @staticmethod
    def _join_floating_plants(data: FlowData, rows: np.ndarray, ctx: RunContext) -> None:
        """A "plant" whose points stay above the soil is no plant: it joins the plant it touches (or the nearest)."""
        from scipy.spatial import cKDTree

        cloud = data.cloud
        pid = cloud.plant_id[rows]
        h = data.heights_m(rows)
        ids = sorted(data.plants)
        # every plant's lowest point from one pass (not a scan of the plot per plant)
        known = (pid >= 0) & (pid <= max(ids, default=-1))
        low = np.full(max(ids, default=-1) + 1, np.inf)
        np.minimum.at(low, pid[known], h[known])
        lowest = {k: float(low[k]) for k in ids}
        floating = [k for k in ids if np.isfinite(lowest[k]) and lowest[k] > FLOAT_M]
        standing = [k for k in ids if k not in floating and np.isfinite(lowest[k])]
        if not floating or not standing:
            return
        pts = data.metric(rows)
        on = np.isin(pid, standing)
        tree = cKDTree(pts[on])
        touch = 3.0 * data.spacing_m
        for k in floating:
            mine = pid == k
            d, j = tree.query(pts[mine], distance_upper_bound=touch)
            hit = pid[on][j[np.isfinite(d)]]
            if len(hit):
                to = int(np.bincount(hit).argmax())
            else:  # touching none: the plant whose base is nearest (bases lie on the soil plane)
                base = np.asarray(data.plants[k].base_m, float)
                to = min(standing, key=lambda j: float(np.linalg.norm(np.asarray(data.plants[j].base_m) - base)))
            cloud.plant_id[rows[mine]] = to
            pid[mine] = to
            for leaf in data.leaves.values():
                if leaf.plant_id == k:
                    leaf.plant_id = to
            where = ", ".join(f"{x:.3f}" for x in np.asarray(data.plants[k].base_m, float))
            ctx.warn(
                f"a piece whose stem column stands at ({where}) m reaches no lower than {100 * lowest[k]:.3g} cm above "
                f"the soil: it is no plant, its {int(mine.sum())} points go to plant {to} "
                f"({'touching it' if len(hit) else 'the nearest'})",
                code="floating_plant",
            )
            del data.plants[k]

    @staticmethod
    def _absorb_small_pieces(
        data: FlowData, rows: np.ndarray, owner: dict[int, int], share: float, ctx: RunContext
    ) -> dict[int, int]:
        """Pieces too small to be leaves of their plant join the leaf or stem they touch, or are unassigned."""
        from laiflow.geometry.plants.pieces import absorb_pieces, small_pieces
        from laiflow.geometry.plants.stems import Slabs

        cloud = data.cloud
        lid = cloud.leaf_id[rows]
        ids, counts = np.unique(lid[lid >= 0], return_counts=True)
        pieces = small_pieces(dict(zip(ids.tolist(), counts.tolist())), owner, min_share=share)
        if not pieces:
            return owner
        stem = cloud.cls[rows] == PointClass.STEM
        joins = absorb_pieces(data.metric(rows), lid, stem, pieces, touch=3.0 * data.spacing_m)
        fate = {"leaf": 0, "stem": 0, "unassigned": 0}
        # each piece's rows (ascending) from one stable sort, not a scan of the plot per piece
        by_piece = Slabs(lid, np.ones(len(lid), dtype=bool))
        for piece, to in joins.items():
            at = rows[by_piece.rows(piece)]
            if to >= 0:
                cloud.leaf_id[at] = to
                cloud.plant_id[at] = owner.get(to, -1)
                if to in data.leaves:
                    data.leaves[to].n_points += len(at)
                fate["leaf"] += 1
            else:
                cloud.leaf_id[at] = -1
                cloud.cls[at] = PointClass.STEM if to == -2 else PointClass.UNASSIGNED
                if to == -1:
                    cloud.plant_id[at] = -1
                fate["stem" if to == -2 else "unassigned"] += 1
            data.leaves.pop(piece, None)
            owner.pop(piece, None)
        ctx.info(
            "%d piece(s) under %.2g of their plant's median leaf are no leaves: %d joined a leaf, %d the stem, "
            "%d unassigned",
            len(joins),
            share,
            fate["leaf"],
            fate["stem"],
            fate["unassigned"],
        )
        data.metrics["small_pieces_absorbed"] = len(joins)
        return owner

    @staticmethod
    def _pot_rims(
        data: FlowData,
        pts: np.ndarray,
        h: np.ndarray,
        ids: np.ndarray,
        low: np.ndarray,
        foot: np.ndarray,
        u: np.ndarray,
        limit: float,
    ) -> np.ndarray:
        """The pieces that are the rim of a pot found below the foot (they touch it and surround the foot).

        ``pts``, ``h`` and ``ids``: the metric points, heights along ``u`` and piece of every leaf
        row; ``low``: the pieces found below the foot.

        Such a piece reaches below ``limit`` and lies all around the foot across up. The rim of a
        pot stands above the soil the stem rises from, so most of its points lie above the foot;
        cut off the pot's wall as a piece of its own (an unclaimed piece the segmentation keeps as
        a leaf, :func:`~laiflow.geometry.segment.leaves.segment_leaves` step 5), it is not "mostly
        below". A leaf touching the pot reaches out to one side of the stem; a rim surrounds it
        (:func:`~laiflow.geometry.plants.pieces.surrounds`). Touching is within 3 point spacings,
        the contact distance of the leaves' seam term (``leaf_contact_shares``).
        """
        from scipy.spatial import cKDTree

        tree = cKDTree(pts[np.isin(ids, low)])
        out = []
        for i in np.setdiff1d(ids[h < limit], low).tolist():  # the other pieces reaching below the limit
            p = pts[ids == i]
            if not surrounds(p, foot, u):
                continue
            d, _ = tree.query(p, distance_upper_bound=3.0 * data.spacing_m)
            if np.isfinite(d).any():
                out.append(i)
        return np.asarray(out, dtype=np.int64)

    def _drop_below_feet(
        self, data: FlowData, stems: list[Stem], ctx: RunContext, margin: float, *, surround: bool = False
    ) -> None:
        """Pieces lying mostly below every stem foot are the pot or soil: their rows become ground.

        A maize leaf grows from a stem node above the soil: even a lowest leaf
        drooping to the ground has most of its blade above the foot of the stem
        it grows from (docs/method.md, Plants). The stem search stops where the
        stem meets the soil (a pot's rim), so what was cut into "leaves" beneath
        the lowest foot is the pot's wall and bottom, or soil clods, in a cloud
        whose soil plane was not found or was taken at the pot's bottom.

        With ``surround`` (up assumed or estimated, no soil plane: "below" may be sideways), a
        piece is the pot only if its points also surround the lowest foot across up (the foot
        lies inside their convex hull, :func:`~laiflow.geometry.plants.pieces.surrounds`): a pot
        or soil disc lies all around the stem, while the leaves of a plant lying on its side
        that the wrong up puts below its "foot" reach out to one side of it.
        """
        cloud = data.cloud
        rows = np.flatnonzero(cloud.leaf_id >= 0)
        if not len(rows):
            return
        u = data.up_vector()
        foot_stem = min(stems, key=lambda s: float(np.asarray(s.foot, float) @ u))
        foot = np.asarray(foot_stem.foot, float)
        limit = float(foot @ u) - margin * data.spacing_m
        pts = data.metric(rows)
        h = pts @ u
        ids = cloud.leaf_id[rows]
        # median below the limit: more than half of the piece's points are (counted, not sorted)
        n_all = np.bincount(ids)
        n_low = np.bincount(ids[h < limit], minlength=len(n_all))
        low = np.flatnonzero(2 * n_low > n_all)
        if surround and len(low):
            low = np.array([i for i in low.tolist() if surrounds(pts[ids == i], foot, u)], dtype=np.int64)
        if not len(low):
            self._raised_plants(data, foot_stem)
            return
        rims = self._pot_rims(data, pts, h, ids, low, foot, u, limit)
        low = np.r_[low, rims]
        gone = rows[np.isin(ids, low)]
        cloud.leaf_id[gone] = -1
        cloud.cls[gone] = PointClass.GROUND
        for i in low.tolist():
            data.leaves.pop(int(i), None)
        _renumber_leaves(data)
        rim_note = f" or are the rim around it of such a piece ({len(rims)})" if len(rims) else ""
        msg = (
            f"{len(low)} leaf-like piece(s) ({len(gone)} points) lie mostly below the lowest stem foot"
            f"{rim_note}: a pot or soil, not leaves; their points are counted as ground (if they are leaves: "
            f"--set {self.id}.below_foot_spacing=null keeps them)"
        )
        # The plant height of Eq. 8 was measured from the base plane, here under the pot
        # (every base lies on that plane, so the lowest foot rises least above it).
        rise_m = float((foot - np.asarray(foot_stem.base, float)) @ u)
        if rise_m > POT_DEPTH_SPACINGS * data.spacing_m:
            # laiflow.run runs the flow again with the soil through the lowest foot (the pot's rim)
            ux, uy, uz = (float(x) for x in u)
            rim = GroundPlane.given((ux, uy, uz, -float(u @ foot) / data.scale_m_per_unit))
            data.pot = Pot(plane=rim, n_points=len(gone))
        h_rec = data.metrics.get("reconstructed_height_units")
        if data.scale_source.startswith("--plant-height") and h_rec and rise_m > 0:
            rise = rise_m / data.scale_m_per_unit
            if 0 < rise < h_rec:
                data.metrics["stem_foot_above_base_m"] = rise_m
                low_by = 1 - ((h_rec - rise) / h_rec) ** 2
                msg += (
                    f"; the plant height was measured from {100 * rise_m:.3g} cm (at this scale) below the stem "
                    f"foot, so if --plant-height is from the soil the areas are {100 * low_by:.0f} % low: give the "
                    "height from the pot's bottom, or --scale"
                )
        if ctx.options.soil_plane is not None:
            # the second pass over a pot (the soil given at its rim): the pot's wall below the rim is
            # expected here, and the run's `pot` warning already says so
            log.info("%s: %s", self.id, msg)
        else:
            ctx.warn(msg, code="below_stem_foot")

    def _raised_plants(self, data: FlowData, foot_stem: Stem) -> None:
        """No plant point reaches the soil: the plants stand raised (a pot on a table), the soil at the foot.

        A plant on the soil reaches it (:data:`FLOAT_M`); where no leaf, stem or piece of any
        plant comes within ``POT_DEPTH_SPACINGS`` spacings (and ``FLOAT_M``) of the base plane,
        and the lowest stem foot stands as high, the plants stand in a pot whose wall the scan
        did not show as pieces (a sparse scan: its few wall points were outliers). The flow runs
        again with the soil through the lowest foot, as for a pot found by its pieces.
        """
        if data.ground is None or not data.ground.found or data.pot is not None:
            return
        u = data.up_vector()
        foot = np.asarray(foot_stem.foot, float)
        rise_m = float((foot - np.asarray(foot_stem.base, float)) @ u)
        depth = max(POT_DEPTH_SPACINGS * data.spacing_m, FLOAT_M)
        plant = np.flatnonzero((data.cloud.cls == PointClass.LEAF) | (data.cloud.cls == PointClass.STEM))
        if rise_m <= depth or not len(plant) or float(data.heights_m(plant).min()) <= depth:
            return
        ux, uy, uz = (float(x) for x in u)
        data.pot = Pot(plane=GroundPlane.given((ux, uy, uz, -float(u @ foot) / data.scale_m_per_unit)), n_points=0)
        log.info(
            "%s: no plant point comes within %.3g m of the soil plane and the lowest stem foot stands %.3g m "
            "above it: the plants stand raised (a pot)",
            self.id,
            depth,
            rise_m,
        )


def _renumber_leaves(data: FlowData) -> None:
    """Leaf ids 0, 1, 2, ... again after leaves were dropped, in the same order (leaves.csv, segmented.ply)."""
    old = sorted(data.leaves)
    if old == list(range(len(old))):
        return
    ids = data.cloud.leaf_id
    lut = np.full(max(int(ids.max()), old[-1] if old else 0) + 2, -1, dtype=ids.dtype)  # index -1: no leaf
    for new, o in enumerate(old):
        lut[o] = new
    ids[:] = lut[ids]
    leaves = {}
    for new, o in enumerate(old):
        leaf = data.leaves[o]
        leaf.id = new
        leaves[new] = leaf
    data.leaves = leaves


class Whorl(Stage):
    """Each plant's stem column above the base of its highest leaf: its whorl leaves, flagged ``whorl``."""

    name = "plants.whorl"
    version = "1.0"
    summary = "whorl leaves: what stands in each plant's stem column above its highest leaf's base, as leaves"
    requires = ("cloud", "scale", "leaves", "plants")
    provides = ("whorl",)

    class Params(StageParams):
        min_leaf_share: float = param(
            MIN_LEAF_SHARE,
            "least points of a whorl leaf over its plant's median leaf; smaller pieces stay stem",
            gt=0,
            le=1,
        )
        touch_spacing: float = param(
            3.0, "points closer than this many point spacings are one piece", unit="spacing", gt=0
        )

    params: Params

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.flow.data import Leaf
        from laiflow.geometry.plants.stems import Slabs
        from laiflow.geometry.plants.whorl import whorl_pieces

        cloud = data.cloud
        if not data.plants or not data.leaves:
            return data
        up = data.up_vector()
        rows = np.flatnonzero(((cloud.cls == PointClass.LEAF) | (cloud.cls == PointClass.STEM)) & (cloud.plant_id >= 0))
        pid = cloud.plant_id[rows]
        next_id = max(data.leaves) + 1
        found: dict[int, int] = {}
        # each plant's rows (ascending) from one stable sort, not a scan of the plot per plant
        by_plant = Slabs(pid, np.ones(len(pid), dtype=bool))
        for k in sorted(data.plants):
            mine = rows[by_plant.rows(k)]
            if not len(mine):
                continue
            pieces, column, stacked = whorl_pieces(
                data.metric(mine),
                data.heights_m(mine),
                cloud.cls[mine] == PointClass.STEM,
                np.where(cloud.cls[mine] == PointClass.LEAF, cloud.leaf_id[mine], -1),
                up,
                touch=float(self.params.touch_spacing) * data.spacing_m,
                min_share=float(self.params.min_leaf_share),
            )
            for i, piece in enumerate(pieces):
                at = mine[piece]
                cloud.cls[at] = PointClass.LEAF
                if i in stacked:  # the lower part of a rolled leaf whose upper part segmentation found
                    lid = stacked[i]
                    leaf = data.leaves[lid]
                    leaf.n_points += len(at)
                    leaf.midrib_m = None  # the midrib followed the upper part only: the fit finds the whole leaf's
                    leaf.fit_cache = None
                else:
                    lid = next_id
                    next_id += 1
                    data.leaves[lid] = Leaf(id=lid, plant_id=k, n_points=len(at), flags=["whorl"])
                cloud.leaf_id[at] = lid
            for lid in column:
                if lid in data.leaves and "whorl" not in data.leaves[lid].flags:
                    data.leaves[lid].flags.append("whorl")
            n_new = len(pieces) - len(stacked) + len(column)
            if n_new:
                found[k] = n_new
        data.metrics["whorl_leaves"] = sum(found.values())
        if found:
            ctx.info(
                "%d whorl leaf/leaves on %d plant(s): in the stem column above the plant's highest leaf base "
                "(flag whorl in leaves.csv)",
                sum(found.values()),
                len(found),
            )
        return data
