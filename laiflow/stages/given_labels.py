"""Stages that take the soil, the leaves and the plants from label columns of the input.

For clouds segmented beforehand (labelled by hand in CloudCompare, by a neural
segmenter, or laiflow's own ``segmented.ply``): ``ground.given_labels`` reads the soil
from a class column, ``segment.given_labels`` the leaf of every point from an integer
column and ``plants.given_labels`` the plant of every point from another. The ids are
kept as given (not renumbered); a negative value is "none". The built-in flow
``measure`` runs them instead of RANSAC, clustering, skeleton, SKF and stems.
"""

from __future__ import annotations

import numpy as np

from laiflow.cloud import Cloud, PointClass
from laiflow.errors import StageError
from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData, GroundPlane, Leaf, Plant
from laiflow.stages.base import Stage, StageParams, param

__all__ = ["GivenGround", "GivenLeaves", "GivenPlants", "integer_columns", "label_values"]

_INT32 = np.iinfo(np.int32)


def _labels_or_reason(values: np.ndarray) -> tuple[np.ndarray | None, str]:
    """(int64 labels, "") for an integer-valued column, else (None, why not).

    Integer and boolean columns qualify, and float columns holding whole numbers
    (CloudCompare stores scalar fields as float); NaN in a float column is "no label" (-1).
    """
    v = np.asarray(values)
    if v.dtype.kind == "b":
        return v.astype(np.int64), ""
    if v.dtype.kind in "iu":
        if v.size and (int(v.min()) < _INT32.min or int(v.max()) > _INT32.max):
            return None, "holds values outside the 32-bit integer range"
        return v.astype(np.int64), ""
    if v.dtype.kind != "f":
        return None, f"is not numeric ({v.dtype})"
    finite = np.isfinite(v)
    f = v[finite]
    if np.isinf(v).any():
        return None, "holds infinite values"
    whole = f == np.round(f)
    if not whole.all():
        return None, f"holds non-integer values (e.g. {f[~whole][0]:.6g})"
    if f.size and (f.min() < _INT32.min or f.max() > _INT32.max):
        return None, "holds values outside the 32-bit integer range"
    out = np.full(len(v), -1, dtype=np.int64)
    out[finite] = f.astype(np.int64)
    return out, ""


def integer_columns(cloud: Cloud) -> list[str]:
    """Names of the cloud's fields usable as labels (integer-valued), in file order."""
    return [name for name, v in cloud.fields.items() if _labels_or_reason(v)[0] is not None]


def _find(cloud: Cloud, name: str) -> str | None:
    """The field called ``name``, or the one field equal to it ignoring case."""
    if name in cloud.fields:
        return name
    same = [k for k in cloud.fields if k.lower() == name.lower()]
    return same[0] if len(same) == 1 else None


def label_values(cloud: Cloud, name: str, *, stage: str, option: str) -> np.ndarray:
    """The integer column ``name`` of ``cloud`` as (N,) int64 labels, or a one-line StageError.

    Parameters
    ----------
    cloud : Cloud
    name : str
        Field name (matched exactly, else case-insensitively when that is unambiguous).
    stage : str
        Stage id, the error's prefix.
    option : str
        How the user sets the column (e.g. ``--labels NAME``), for the error's hint.

    Returns
    -------
    (N,) ndarray of int64
        Row-aligned with the cloud; NaN of a float column is -1.

    Raises
    ------
    StageError
        The column is missing or not integer-valued; the message lists the columns that are.
    """
    src = cloud.source or "the input"
    usable = integer_columns(cloud)
    have = f"its integer columns are {', '.join(usable)}" if usable else "it has no integer column"
    if not usable and cloud.fields:
        have += f" (columns besides x, y, z, colours and normals: {', '.join(cloud.fields)})"
    key = _find(cloud, name)
    if key is None:
        raise StageError(stage, f"{src} has no column {name!r}; {have}; pass {option}")
    values, why = _labels_or_reason(cloud.fields[key])
    if values is None:
        raise StageError(stage, f"column {key!r} of {src} {why}, so it holds no labels; {have}; pass {option}")
    return values


class GivenGround(Stage):
    """The soil from points a class column labels ground; without any, the base below the lowest points."""

    name = "ground.given_labels"
    version = "1.0"
    summary = (
        "soil plane fitted to the points a class column labels ground; "
        "none labelled: the plane normal to --up (or +z) through the lowest points"
    )
    requires = ("cloud",)
    provides = ("ground",)

    class Params(StageParams):
        column: str | None = param(
            None,
            "integer column whose ground_values mark the soil (class, LAS classification); null: no soil points",
        )
        ground_values: list[int] = param(
            [0], "values of column that are soil (laiflow's class code 0; 2 in the ASPRS classification of LAS files)"
        )

    params: Params

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry._core.spacing import point_spacing
        from laiflow.geometry.ground.foot import fallback_base
        from laiflow.geometry.ground.labelled import labelled_soil_plane

        p = self.params
        cloud = data.cloud
        pts = cloud.points
        try:
            data.spacing = point_spacing(pts, rng=ctx.rng())
        except ValueError:
            raise StageError(
                self.id, f"the {len(pts)} points sit at too few distinct locations to hold a surface"
            ) from None
        if ctx.options.soil_plane is not None:
            # a plane given by laiflow.run (its second pass over a potted plant) is the soil
            data.ground = GroundPlane.given(ctx.options.soil_plane)
            ctx.info("base: pot rim (%s)", data.ground.reason)
            return data
        up = None if data.up is None else np.asarray(data.up, dtype=float)
        axis = "--up" if up is not None else "+z (assumed: pass --up if the cloud's up axis is another)"
        u = up if up is not None else np.array([0.0, 0.0, 1.0])
        if p.column is not None:
            values = label_values(cloud, p.column, stage=self.id, option=f"--set {self.id}.column=NAME")
            soil = np.isin(values, p.ground_values)
            n_soil = int(soil.sum())
            if n_soil:
                cloud.cls[soil] = PointClass.GROUND
                rest = pts[~soil]
                towards = u  # --up; else from the soil towards the other points (the plants)
                if up is None and len(rest):
                    rise = np.median(rest, axis=0) - np.median(pts[soil], axis=0)
                    towards = rise if np.linalg.norm(rise) > 0 else u
                try:
                    normal, offset = labelled_soil_plane(pts[soil], towards=towards)
                    reason = f"least-squares plane of the {n_soil} points column {p.column!r} labels ground"
                except ValueError as exc:
                    normal, offset = u, -float(np.median(pts[soil] @ u))
                    reason = f"the plane normal to {axis} through the {n_soil} points labelled ground"
                    ctx.warn(f"{exc}: the soil is {reason}", code="ground_degenerate")
                data.ground = GroundPlane(np.asarray(normal, float), float(offset), True, reason)
                ctx.info("base: soil plane (%s)", reason)
                return data
            ctx.warn(
                f"no point of column {p.column!r} has a ground value ({', '.join(map(str, p.ground_values))}); "
                f"set the soil's values with --set {self.id}.ground_values=[VALUE,...]",
                code="no_ground_labelled",
            )
        base = fallback_base(pts[data.plant_mask()], up=u, spacing=data.spacing)
        reason = f"no point labelled ground: the plane normal to {axis} through the {base.how}"
        data.ground = GroundPlane(u.copy(), base.offset, False, reason)
        ctx.info("base: %s", base.how)
        ctx.warn(
            f"{reason}; plant heights, --plant-height "
            f"(Eq. 8), inclinations and the projected area are measured from and along it (label the soil and "
            f"name its column with --set {self.id}.column=NAME for a soil plane)",
            code="no_ground",
        )
        return data


class GivenLeaves(Stage):
    """The leaf of every point from an integer column; ids kept as given, negative: not a leaf."""

    name = "segment.given_labels"
    version = "1.0"
    summary = (
        "leaves from an integer column of the input (--labels COLUMN): every value >= 0 one leaf, ids kept; "
        "negative: not a leaf"
    )
    requires = ("cloud",)
    provides = ("leaves",)

    class Params(StageParams):
        column: str = param(
            "leaf_id", "integer column holding each point's leaf id (--labels COLUMN); negative: not a leaf"
        )
        not_leaf: list[int] = param(
            [], "values of column that mark no leaf, as negative values do (e.g. [0] where 0 is unlabelled)"
        )
        stem: list[int] = param(
            [],
            "values of column that mark the stem (e.g. [1] for Label3DMaize): stem points, not measured as a leaf",
        )

    params: Params

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        p = self.params
        cloud = data.cloud
        values = label_values(cloud, p.column, stage=self.id, option="--labels NAME")
        given = (values >= 0) & ~np.isin(values, p.not_leaf)
        part = given & np.isin(values, p.stem)
        leaf = given & ~part
        ids, counts = np.unique(values[leaf], return_counts=True)
        if not len(ids):
            present = np.unique(values)
            shown = ", ".join(map(str, present[:10])) + (" ..." if len(present) > 10 else "")
            raise StageError(
                self.id,
                f"column {p.column!r} marks no point as a leaf (its values: {shown}; leaves are values >= 0 "
                "outside not_leaf and stem); pass --labels with the leaf column, or fix not_leaf/stem",
            )
        was_soil = int(np.count_nonzero(leaf & (cloud.cls == PointClass.GROUND)))
        if was_soil:
            ctx.warn(
                f"{was_soil} points labelled ground are in leaves of column {p.column!r}: taken as leaf",
                code="ground_in_leaves",
            )
        cloud.cls[part] = PointClass.STEM
        cloud.cls[leaf] = PointClass.LEAF
        cloud.leaf_id[leaf] = values[leaf]
        data.leaves = {int(i): Leaf(id=int(i), n_points=int(c)) for i, c in zip(ids, counts)}
        ctx.info(
            "%d leaves from column %r (%d leaf points, %d stem points)",
            len(ids),
            p.column,
            int(leaf.sum()),
            int(part.sum()),
        )
        return data


class GivenPlants(Stage):
    """The plant of every point from an integer column (or one plant); each leaf goes whole to one plant."""

    name = "plants.given_labels"
    version = "1.0"
    summary = (
        "plants from an integer column of the input (plant_id when present, else one plant 0); "
        "each leaf goes whole to the plant most of its points name"
    )
    requires = ("cloud", "scale", "leaves")
    provides = ("plants",)

    class Params(StageParams):
        column: str | None = param(
            None,
            "integer column of each point's plant id (negative: none); null: plant_id if present, else one plant",
        )

    params: Params

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry.plants.owners import leaf_owners

        cloud = data.cloud
        name = self.params.column
        if name is None and "plant_id" in cloud.fields:
            name = "plant_id"
        in_leaf = cloud.leaf_id >= 0
        stem = cloud.cls == PointClass.STEM
        if name is None:
            cloud.plant_id[in_leaf | stem] = 0
            for leaf in data.leaves.values():
                leaf.plant_id = 0
            ctx.warn(
                f"the input has no plant_id column: its {len(data.leaves)} leaves are one plant, id 0 "
                f"(--set {self.id}.column=NAME names a plant column to group them)",
                code="one_plant",
            )
        else:
            values = label_values(cloud, name, stage=self.id, option=f"--set {self.id}.column=NAME")
            owner = leaf_owners(cloud.leaf_id, values)
            for leaf in data.leaves.values():
                leaf.plant_id = int(owner.get(leaf.id, -1))
            ids, inverse = np.unique(cloud.leaf_id[in_leaf], return_inverse=True)
            leaf_plant = np.array([owner.get(int(i), -1) for i in ids], dtype=np.int64)[inverse]
            given = values[in_leaf]
            split = np.unique(cloud.leaf_id[in_leaf][(given != leaf_plant) & (given >= 0)])
            cloud.plant_id[in_leaf] = leaf_plant
            cloud.plant_id[stem] = np.maximum(values[stem], -1)
            if len(split):
                ctx.warn(
                    f"{len(split)} leaves hold points of several plants in column {name!r} (e.g. leaf {split[0]}): "
                    "each went whole to the plant most of its points name",
                    code="leaf_across_plants",
                )
            orphans = sorted(l.id for l in data.leaves.values() if l.plant_id < 0)
            if orphans:
                ctx.warn(
                    f"{len(orphans)} leaves have no plant in column {name!r} (e.g. leaf {orphans[0]}): they count in "
                    "the totals but in no plant",
                    code="leaves_without_plant",
                )
        data.plants = self._plants(data)
        return data

    @staticmethod
    def _plants(data: FlowData) -> dict[int, Plant]:
        """Each plant with its base: its lowest leaf or stem point along up (metric)."""
        cloud = data.cloud
        rows = np.flatnonzero(((cloud.cls == PointClass.LEAF) | (cloud.cls == PointClass.STEM)) & (cloud.plant_id >= 0))
        if not len(rows):
            return {}
        h = data.heights_m(rows)
        order = np.lexsort((h, cloud.plant_id[rows]))
        pid = cloud.plant_id[rows][order]
        first = order[np.r_[True, pid[1:] != pid[:-1]]]
        return {
            int(cloud.plant_id[rows[i]]): Plant(id=int(cloud.plant_id[rows[i]]), base_m=data.metric(rows[i]))
            for i in first
        }
