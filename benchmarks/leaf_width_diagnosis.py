"""Where ``area.leaf_surface``'s excess comes from, per truth leaf of one scene: length, width, outline, lattice.

    python benchmarks/leaf_width_diagnosis.py --family test-phone --scene pot-arching-s4000 [--no-fattening]

The scene is generated as ``benchmarks/accuracy.py`` generates it; while it is made, the generator's
own per-point record of which points are fattened or mixed edge pixels (``edge`` of
:func:`laiflow.synth.scan.sample_phone` / ``sample_tls``, kept through ``perturb_hits``) is captured
and matched to the cloud rows (the estimator never sees it). Every truth leaf (its labelled points,
as the ``measure`` flow hands them over) is measured by :func:`~laiflow.geometry.area.som.leaf_surface_area`
on its own fitted leaf frame; the truth blade's vertices are put into the same frame, so widths are
compared like for like, in bands over 0.1-0.9 of the length (medians over the bands; the truth's
margins in a band are the means of its vertices' extremes over five slices of the band):

* ``band``: :func:`~laiflow.geometry.leaf.margins.band_edges` width (the points' outer quantiles);
* ``deconv``: that width deconvolved by the measured normal blur (what ``_deblur_offset`` aims at);
* ``half``: the width between the outermost crossings of half the band's plateau density
  (a margin that needs no blur sigma: a symmetric blur keeps it on the true margin);
* ``outline``: the alpha-shape outline's width; ``lattice``: the final lattice's side columns.

Also per leaf: the share of edge points, the area error of the default and of the same estimator
on the leaf's non-edge points only, the length error (frame length against the truth's midrib), and the
in-surface blur of the non-edge points (from their mass past the true margin: a blurred half-plane puts
``rho sigma / sqrt(2 pi)`` past its edge) beside their normal blur
(:func:`~laiflow.geometry.leaf.blur.normal_noise`): the isotropy that the deconvolution assumes.
``--no-fattening`` regenerates the scene with the scan model's ``fatten_m`` and ``edge_mix`` at 0,
``--no-holes`` with its ``hole_share`` at 0 (the phone model's extra textureless holes).
"""

from __future__ import annotations

import argparse
import itertools
from dataclasses import replace
from typing import Any

import numpy as np
from scipy.spatial import cKDTree


def half_level_width(t: np.ndarray) -> float:
    """Width between the outermost crossings of half the plateau density of a band's ``t`` values, metres.

    The plateau is the median density of the histogram bins (20 over the band's 2-98 % range, the
    range widened by a quarter on each side) whose centres lie in the middle half of the points
    (q25-q75); each margin is the outermost bin pair crossing half of it, linearly interpolated.
    """
    if len(t) < 20:
        return float("nan")
    q02, q25, q75, q98 = np.quantile(t, [0.02, 0.25, 0.75, 0.98])
    pad = 0.25 * (q98 - q02)
    edges = np.linspace(q02 - pad, q98 + pad, 31)
    dens, _ = np.histogram(t, edges)
    c = 0.5 * (edges[1:] + edges[:-1])
    mid = (c >= q25) & (c <= q75)
    if not mid.any():
        return float("nan")
    half = 0.5 * float(np.median(dens[mid]))
    above = np.flatnonzero(dens >= half)
    i, j = above[0], above[-1]

    def cross(a: int, b: int) -> float:  # a outside (below half), b inside (at or above)
        if a < 0 or a >= len(c):
            return float(c[b])
        return float(c[a] + (half - dens[a]) / max(dens[b] - dens[a], 1e-12) * (c[b] - c[a]))

    return cross(j + 1, j) - cross(i - 1, i)


def scene_with_edges(
    family: str, scene: str, no_fattening: bool, no_holes: bool = False
) -> tuple[Any, np.ndarray, np.ndarray]:
    """The scene, its metric points and the generator's per-row edge flag (all False without a record)."""
    import laiflow.synth.scan as scanmod
    from laiflow.synth.families import family_scenes
    from laiflow.synth.scan import SCAN_MODELS

    specs = [s for s in family_scenes(family) if s.name == scene]
    if not specs:
        raise SystemExit(f"no scene {scene!r} in {family}: {', '.join(s.name for s in family_scenes(family))}")
    spec = specs[0]
    captured: dict[str, Any] = {}
    original = scanmod.perturb_hits

    def capture(*args: Any, **kwargs: Any) -> Any:
        captured["hits"] = original(*args, **kwargs)
        return captured["hits"]

    over: dict[str, Any] = {}
    if no_fattening or no_holes:
        model = SCAN_MODELS[spec.kwargs["scan"]]
        if no_fattening:
            model = replace(model, fatten_m=(0.0, 0.0), edge_mix=(0.0, 0.0))
        if no_holes:
            model = replace(model, hole_share=(0.0, 0.0))
        over["scan"] = model
    scanmod.perturb_hits = capture  # type: ignore[assignment]
    try:
        sc = spec.make(**over)
    finally:
        scanmod.perturb_hits = original  # type: ignore[assignment]
    pts = sc.metric_points()
    edge = np.zeros(len(pts), bool)
    hits = captured.get("hits")
    if hits is not None and "edge" in hits:
        d, i = cKDTree(hits["points"]).query(pts)
        ok = d < 1e-6
        edge[ok] = np.asarray(hits["edge"], bool)[i[ok]]
    return sc, pts, edge


def main() -> None:
    from laiflow.geometry.area.som import DEBLUR_SPAN, leaf_surface_area
    from laiflow.geometry.leaf.blur import deconvolved_width, normal_noise
    from laiflow.geometry.leaf.margins import band_edges
    from laiflow.geometry.leaf.outline import fit_once, outline_edges

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", default="test-phone")
    ap.add_argument("--scene", default="pot-arching-s4000")
    ap.add_argument("--no-fattening", action="store_true")
    ap.add_argument("--no-holes", action="store_true", help="the phone model's extra textureless holes off")
    ap.add_argument("--bands", type=int, default=8)
    a = ap.parse_args()
    sc, pts_all, edge = scene_with_edges(a.family, a.scene, a.no_fattening, a.no_holes)
    lab = np.asarray(sc.labels["leaf_id"])
    surf = sc.surfaces
    true_area = {int(lf["id"]): float(lf["area_m2"]) for lf in sc.truth["leaves"]}
    drawn = (sc.truth.get("scan") or {}).get("drawn", {})
    print(
        f"{a.family} {a.scene}{' without fattening' if a.no_fattening else ''}"
        f"{' without phone holes' if a.no_holes else ''}: {len(pts_all):,} points, "
        f"edge points {edge.mean():.1%}; fatten_m {1000 * drawn.get('fatten_m', 0.0):.1f} mm, "
        f"depth_sigma {1000 * drawn.get('depth_sigma_m', 0.0):.1f} mm"
    )
    cols = (
        "| leaf | points | edge | area | area, non-edge only | length | width: band | deconv | half | outline "
        "| lattice | lattice excess per side mm | in-surface blur mm (non-edge) | normal blur mm (non-edge) "
        "| lattice width excess over the truth's integrated width: base tenth / middle / tip tenth |"
    )
    print(cols)
    print("|" + "---|" * (cols.count("|") - 1))
    errs, errs_ne, tot, tot_ne, tot_true = [], [], 0.0, 0.0, 0.0
    for lid in sorted(int(x) for x in set(lab[lab >= 0].tolist())):
        m = lab == lid
        pts, e = pts_all[m], edge[m]
        if len(pts) < 60 or lid not in true_area:
            continue
        fit = fit_once(pts, rng=lid)
        fr, lc = fit.frame, fit.coords
        res = leaf_surface_area(pts, fit=fit)
        verts = np.unique(surf.triangles[surf.leaf_id == lid])
        tc = fr.coords(surf.vertices[verts])
        true_len = float(np.ptp(surf.vparam[verts, 0]))
        bounds = fr.base_s + fr.length_m * np.linspace(*DEBLUR_SPAN, a.bands + 1)
        cen = 0.5 * (bounds[1:] + bounds[:-1])
        tw = np.full((a.bands, 2), np.nan)
        half = np.full(a.bands, np.nan)
        use = lc.inlier
        for k, (b0, b1) in enumerate(itertools.pairwise(bounds)):
            # the truth's margins: mean of the vertices' extremes over 5 slices of the band (the band's
            # own extremes would be its widest point)
            sub = [tc.t[(tc.s >= c0) & (tc.s < c1)] for c0, c1 in itertools.pairwise(np.linspace(b0, b1, 6))]
            if all(len(x) > 2 for x in sub):
                tw[k] = np.mean([x.min() for x in sub]), np.mean([x.max() for x in sub])
            half[k] = half_level_width(lc.t[use & (lc.s >= b0) & (lc.s < b1)])
        truew = tw[:, 1] - tw[:, 0]
        left, right, _ = band_edges(lc.s[use], lc.t[use], bounds, min_points=10)
        sigma = normal_noise(lc.s[use], lc.t[use], lc.h[use])
        ol, orr = outline_edges(fit.outline(), cen)
        lat = fr.coords(res.lattice.reshape(-1, 3))
        ls, lt = lat.s.reshape(res.lattice.shape[:2]), lat.t.reshape(res.lattice.shape[:2])
        latw = np.interp(cen, ls[:, 0], lt[:, -1] - lt[:, 0])
        # in-surface blur of the non-edge points, from their mass past the true margin
        bi = np.clip(np.searchsorted(bounds, lc.s) - 1, 0, a.bands - 1)
        inb = (lc.s >= bounds[0]) & (lc.s < bounds[-1]) & ~e
        lo, hi = tw[bi, 0], tw[bi, 1]
        past = np.where(lc.t > 0.5 * (lo + hi), lc.t - hi, lo - lc.t)[inb]
        sig_p = np.sqrt(2 * np.pi) * np.sum(past > 0) * np.nanmean(truew) / (2 * max(inb.sum(), 1))
        ne = use & ~e
        sig_n = normal_noise(lc.s[ne], lc.t[ne], lc.h[ne]) if ne.sum() > 20 else float("nan")
        # the width integrated along the whole length (20 bands): base tenth, middle, tip tenth
        fb = fr.base_s + fr.length_m * np.linspace(0.0, 1.0, 21)
        fc = 0.5 * (fb[1:] + fb[:-1])
        ftw = np.array(
            [
                np.ptp(tc.t[(tc.s >= b0) & (tc.s < b1)]) if ((tc.s >= b0) & (tc.s < b1)).sum() > 2 else 0.0
                for b0, b1 in itertools.pairwise(fb)
            ]
        )
        flw = np.interp(fc, ls[:, 0], lt[:, -1] - lt[:, 0])
        parts = [slice(0, 2), slice(2, 18), slice(18, 20)]
        excess = [float(np.sum(flw[p] - ftw[p]) / np.sum(ftw)) for p in parts]
        a_ne = leaf_surface_area(pts[~e], rng=lid).area_m2 if (~e).sum() >= 60 else float("nan")

        def rel(w: np.ndarray, truew: np.ndarray = truew) -> str:
            return f"{100 * np.nanmedian(w / truew - 1):+.1f} %"

        err, err_ne = res.area_m2 / true_area[lid] - 1, a_ne / true_area[lid] - 1
        errs.append(err)
        errs_ne.append(err_ne)
        tot, tot_ne, tot_true = tot + res.area_m2, tot_ne + a_ne, tot_true + true_area[lid]
        print(
            f"| {lid} | {len(pts)} | {e.mean():.0%} | {100 * err:+.1f} % | {100 * err_ne:+.1f} % "
            f"| {100 * (fr.length_m / true_len - 1):+.1f} % | {rel(right - left)} "
            f"| {rel(deconvolved_width(right - left, sigma))} | {rel(half)} | {rel(orr - ol)} | {rel(latw)} "
            f"| {500 * np.nanmedian(latw - truew):.1f} | {1000 * sig_p:.1f} | {1000 * sig_n:.1f} | "
            + " / ".join(f"{100 * x:+.1f}" for x in excess)
            + " % |"
        )
    print(
        f"median |area error| {100 * np.median(np.abs(errs)):.1f} %, total {100 * (tot / tot_true - 1):+.1f} %; "
        f"non-edge points only: {100 * np.nanmedian(np.abs(errs_ne)):.1f} %, {100 * (tot_ne / tot_true - 1):+.1f} %"
    )


if __name__ == "__main__":
    main()
