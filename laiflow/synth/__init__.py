"""Synthetic maize plots with exact ground truth.

:func:`make_scene` builds plants at growth stages V5-V10 on rough soil (other
leaf shapes, stages, pots and plant-only clouds with ``shape=`` and ``setting=``), samples
them like a multi-view-stereo reconstruction (virtual cameras, ray-cast
visibility, depth noise, textureless holes, mismatches, floaters), applies an
SfM-like similarity transform, and returns the cloud, per-point labels and a
JSON-able truth dict (schema ``laiflow.truth/1``). :func:`write_scene` /
:func:`load_truth` store and find that truth beside a cloud file.

Parameters of :func:`make_scene` (all keyword-only):

=====================  =============  ========  =============================================
parameter              default        unit      meaning
=====================  =============  ========  =============================================
``layout``             ``"exp6"``     --        ``exp1``..``exp6`` (Zermas et al. Fig. 8),
                                                ``grid`` or ``row`` (see :mod:`.layout`)
``n_plants``           None           plants    with an ``exp*`` layout: one row of n plants;
                                                with ``grid``: fill the grid row by row
``rows``               None (2)       rows      ``grid`` only
``plants_per_row``     None           plants    ``grid`` only (else from ``n_plants``)
``seed``               0              --        seeds every random choice
``stage``              None           V stage   int (all plants) or one per plant; None:
                                                one stage for the scene drawn from 5-10
``density``            1.0            --        pixels per camera x density (point count is
                                                proportional: see below)
``noise``              0.002          m per m   depth-noise std along the ray per metre of
                                                range (cameras are ~1.3-2 m away: 3-4 mm)
``holes``              0.3            share     share of leaves with 1-3 textureless
                                                elliptical holes (1-4 cm)
``mismatch``           0.01           share     hits displaced 3-15 cm along the ray
``floaters``           0.003          share     uniform floaters in the plant box, relative
                                                to the number of surface points (noise)
``ground_keep``        0.12           share     share of soil hits kept (soil is sparser)
``n_cameras``          24             cameras   on the rings (paper: 18-24 images)
``camera_heights_m``   (0.9, 1.6)     m         ring heights, cameras alternate
``camera_distance_m``  1.2            m         ring radius beyond the plot half-diagonal
``min_cos``            0.1            --        hits seen more obliquely are not reconstructed
``fold_deg``           15             deg       mean V-fold of the blades across the midrib
``wave_amp_m``         0.003          m         mean amplitude of the wavy margins
``soil_roughness_m``   0.008          m         std of the soil height field
``soil_margin_m``      0.3            m         soil beyond the leaves' footprint
``transform``          True           --        apply tilt/rotation/translation/scale
``max_tilt_deg``       30             deg       largest tilt of the vertical
``scale_range``        (0.3, 5.0)     units/m   SfM scale drawn log-uniformly
``projected_cell_m``   0.002          m         raster cell of the projected-area truth
``shuffle``            True           --        random row order (as MVS output has none)
``shape``              None           --        a :class:`~laiflow.synth.models.ShapeModel`
                                                (leaf shape and plant build, e.g.
                                                ``SHAPE_MODELS["arching"]``); None: today's
                                                generator, bit for bit
``setting``            ``"soil"``     --        ``"soil"`` (a rough field), ``"pot"`` (one
                                                pot per plant on a floor or a table, see
                                                :mod:`.pots`) or ``"plant_only"`` (no soil,
                                                no pot: the stem cut at its foot)
``scan``               None           --        a :class:`~.scan.ScanModel` (e.g.
                                                ``SCAN_MODELS["phone"]``): how the scene is
                                                scanned; None: the ring-camera MVS above,
                                                bit for bit as before scan models existed
``row_bend_m``         0.0            m         rows as concentric arcs: row 0's sagitta
                                                over its length (see :mod:`.layout`)
``positions_m``        None           m         (P, 2) plant positions instead of the
                                                layout's (tiles of :func:`.field.make_field`)
=====================  =============  ========  =============================================

Scan models (``scan=``, :mod:`.scan`): a ``kind`` and ranges ``(lo, hi)``, one
value drawn per scene (``points_per_plant`` log-uniformly, integer fields as
integers; ``hole_size_m`` per hole, ``range_bias_m`` per station) from the
scene's ``scan`` seed stream. Named models in ``SCAN_MODELS``: ``mvs`` (no
perturbation), ``mvs-pose``, ``mvs-pose-2mm``, ``mvs-pose-5mm``, ``mvs-corr``,
``mvs-field``, ``phone``, ``tls``, ``tls-1`` (ranges in :data:`.scan.SCAN_MODELS`).
With ``phone`` and ``tls``, the ring-camera parameters (``n_cameras``,
``camera_heights_m``, ``camera_distance_m``) are unused; ``tls`` also ignores
``noise``, ``mismatch`` and every textureless hole (a laser needs no texture).

======================  ===========  ========  ======  ============================================
field                   default      unit      kinds   meaning
======================  ===========  ========  ======  ============================================
``kind``                ``"mvs"``    --        --      ``mvs``, ``phone`` or ``tls``
``pose_shift_m``        (0, 0)       m         all     per camera a translation uniform in the ball
                                                       of this radius (camera pose error)
``pose_rot_deg``        (0, 0)       deg       all     per camera a rotation about its eye, angle
                                                       uniform in the ball of this radius
``depth_sigma_m``       (0, 0)       m         all     std of a smooth depth error field per camera
                                                       (correlated noise, along the rays)
``depth_corr_m``        (0.02, 0.05) m         all     its correlation length l (covariance
                                                       exp(-r^2 / 2 l^2))
``density_ratio``       (1, 1)       --        all     densest / sparsest share of points kept,
                                                       smoothly across the scene (keep 1/r..1)
``noise_ratio``         (1, 1)       --        all     largest / smallest noise multiplier across
                                                       the scene (1/sqrt(r)..sqrt(r))
``field_length_m``      (0.2, 0.5)   m         all     correlation length of those two fields
``edge_mix``            (0, 0)       share     phone,  fattened pixels (phone) or edge-straddling
                                               tls     beams (tls) given a mixed fg/bg depth
``points_per_plant``    (2e3, 3e4)   points    phone   plant points after decimation (x ``density``)
``fatten_m``            (0.002,      m         phone   reach of the foreground beyond depth edges
                        0.005)                         (bridges gaps up to ~2x)
``hole_share``          (0.4, 0.8)   share     phone   leaves with 1-4 extra textureless holes
``hole_size_m``         (0.02, 0.06) m         phone   semi-axis along the blade of each such hole
                                                       (0.3-0.7 of the half-width across)
``orbit_distance_m``    (0.4, 1.0)   m         phone   orbit beyond the stems' half-diagonal
``loops``               (1, 2)       loops     phone   irregular loops at 0.9-1.6 (one) or 0.4-0.9
                                                       and 1.1-1.8 (two) x the plant height
``cameras_per_loop``    (24, 36)     photos    phone   photos per loop
``fov_deg``             (60, 70)     deg       phone   horizontal field of view (4:3, 2 mm pixels
                                                       at the aim distance)
``stations``            (1, 3)       --        tls     scanner stations, spread in azimuth
``station_distance_m``  (1.5, 3.0)   m         tls     horizontal distance from the plot centre
``station_height_m``    (1.0, 2.0)   m         tls     height of the scanner
``angular_step_deg``    (0.04, 0.08) deg       tls     angular resolution (divided by sqrt(``density``))
``range_sigma_m``       (0.001,      m         tls     independent range noise std
                        0.005)
``range_bias_m``        (-0.002,     m         tls     range bias, per station
                        0.002)
``beam_m``              (0.003,      m         tls     beam footprint diameter (mixed pixels)
                        0.006)
======================  ===========  ========  ======  ============================================

With a scan model the truth gains ``scan``: ``name`` (the ``SCAN_MODELS`` key
or None), ``kind``, ``ranges``, ``drawn`` (the scene's values),
``points_per_plant`` (labelled points per plant), ``cameras`` (``eye_m``,
``target_m`` and, when drawn, ``pose_shift_m``, ``pose_rot_deg`` (rotation
vector, degrees), ``range_bias_m``), ``n_edge_points``, and for ``phone``
``n_extra_holes`` and ``decimation``; ``params.scan`` holds the model. Areas,
lengths, heights and projected area do not depend on the scan. Fattened,
bridging and mixed points are labelled like mismatches: the nearest surface's
labels within 1 cm, else noise. ``scene.camera_index`` gives each row's camera.

Shape models (:mod:`.models`): ``SHAPE_MODELS`` holds ``today``, ``arching``,
``twisted``, ``ruffled``, ``section``, ``whorl``, ``plants`` and ``varied``;
each field is a range (None: today's law). An explicit ``stage`` overrides a
model's ``stages``. Their draws come from a seed stream of their own, after
today's, so ``shape=None, setting="soil"`` gives today's cloud, labels and
truth bit for bit.

Point count: points are proportional to ``density``. The default scene
(exp6, seed 0) has 193 k points (48 % leaf, 48 % soil, 3 % stem, 1 % noise) and
takes ~5 s on an idle 2-core machine (~10 s under heavy load); ``density=5``
gives ~0.97 M points (~16 s loaded) and ``density=15`` ~2.9 M (~45 s loaded).
A shape model's 6-plant scene takes 1.0-1.4 x as long as today's, ``varied``
(every axis, finer blade meshes, resting leaves) 1.8-2.0 x (``docs/synth.md``).

Truth (``scene.truth``): ``schema``, ``units`` ("m"), ``seed``, ``params``,
``scale_units_per_m``, ``transform`` (4 x 4, metres -> cloud input
coordinates ``cloud.input_points``), ``up`` (unit vector in cloud
coordinates), ``ground_plane`` (``normal``, ``offset``: ``normal . x + offset
= 0`` for the mean soil plane z = 0, in cloud coordinates),
``tallest_plant_height_m``, ``total_leaf_area_m2``, ``projected_leaf_area_m2``
(area of the union of all leaves projected on the ground, 2 mm raster),
``lai_ratio`` (total / projected), ``plot`` (``rows``, ``plants_per_row``,
``n_slots``, ``ground_area_m2`` = rows x plants per row x row spacing x plant spacing,
gaps of the layout included, and ``lai_ground`` = total / that area), ``plants`` (``id``, ``base_m``, ``stage``,
``stem_height_m``, ``height_m`` = highest point of the plant above its stem
foot ``base_m``, ``leaf_area_m2``, ``n_leaves``) and ``leaves`` (``id``, ``plant_id``,
``area_m2``, ``midrib_length_m``, ``max_width_m``, ``visible_fraction`` = area
share in the line of sight of at least one camera (occlusion and framing only;
holes and grazing views are not subtracted), ``hole_fraction`` = area share
inside textureless holes, ``n_points``), ``setting`` and
``height_definition`` (the foot stands on the soil; on the pot's soil; or is
where the plant was cut), ``shape_model`` (its name, or None), ``pot`` (pot
setting: its sizes, ``floor_z_m``). Scenes with a shape model add
``stem_diameter_m`` and ``n_whorl_leaves`` to each plant and ``kind``
(``blade``, ``cupped``, ``rolled``), ``whorl``, ``resting_on`` (leaf id) and
``tip_drop_m`` (tip below the midrib's highest point) to each leaf. Areas,
lengths and widths are measured on a 240 x 32-quad triangulation of each exact
blade surface (against a 4x finer one: area within 0.02 %, midrib 0.001 %,
width 0.13 %); shape-model blades on finer ones where ruffles, twist, curls
or ridges need them (:func:`~laiflow.synth.surfaces.grid_size`: area within
0.07 %, midrib 0.002 %, width 0.25 % of a 4x finer one at the models'
extremes). A rolled or cupped whorl leaf's truth is that of the same blade
unrolled, what a leaf-area meter reads. With a pot or no soil,
``ground_plane`` is the plane z = 0 through the feet (the pots' soil surface;
in a plant-only cloud no surface lies there). Definitions and figures:
``docs/synth.md``.

Labels (``scene.labels``): ``cls`` (uint8 PointClass: 0 ground, 1 stem, 2 leaf,
3 noise = mismatches and floaters more than 1 cm from every surface; those
closer take the nearest surface's labels), ``leaf_id`` and ``plant_id``
(int32, -1 none), row-aligned with ``scene.cloud``. A pot's wall, rim and soil
and the floor or table under it are ground (0).
"""

from __future__ import annotations

from laiflow.synth.files import load_truth, truth_paths, write_scene
from laiflow.synth.layout import IN_ROW_SPACING_M, LAYOUTS, ROW_SPACING_M
from laiflow.synth.models import SHAPE_MODELS, ShapeModel
from laiflow.synth.scan import SCAN_MODELS, ScanModel
from laiflow.synth.scene import SETTINGS, TRUTH_SCHEMA, SynthScene, make_scene

__all__ = [
    "IN_ROW_SPACING_M",
    "LAYOUTS",
    "ROW_SPACING_M",
    "SCAN_MODELS",
    "SETTINGS",
    "SHAPE_MODELS",
    "TRUTH_SCHEMA",
    "ScanModel",
    "ShapeModel",
    "SynthScene",
    "load_truth",
    "make_scene",
    "truth_paths",
    "write_scene",
]
