"""Off-screen figures of a run for notebooks, reports and scripts (no display needed).

Importing this package chooses the off-screen OpenGL backend (:func:`backend`:
OSMesa, else EGL) and sets ``VTK_DEFAULT_OPENGL_WINDOW`` before any VTK render
window exists. Figure functions take the :class:`~laiflow.result.Result` of
:func:`laiflow.run`, return an (H, W, 3) uint8 RGB image and accept ``save=``;
:func:`show` turns an image into a static ``IPython.display.Image``.

>>> import laiflow, laiflow.viz as viz                         # doctest: +SKIP
>>> result = laiflow.run("plot.ply", plant_height=1.2)         # doctest: +SKIP
>>> viz.show(viz.leaves_by_instance(result))                   # doctest: +SKIP
"""

from laiflow.viz.charts import match_plants, occupancy_figure, plant_bar_chart, plot_top_view
from laiflow.viz.figures import cloud_by_class, lattice_figure, leaves_by_instance, skeleton_figure
from laiflow.viz.palette import CLASS_COLORS, KIND_COLORS, instance_colors
from laiflow.viz.render import PRESETS, CameraPreset, backend, save_image, show, to_png
from laiflow.viz.tables import HtmlTable, leaf_table, summary_table, truth_table

__all__ = [
    "CLASS_COLORS",
    "KIND_COLORS",
    "PRESETS",
    "CameraPreset",
    "HtmlTable",
    "backend",
    "cloud_by_class",
    "instance_colors",
    "lattice_figure",
    "leaf_table",
    "leaves_by_instance",
    "match_plants",
    "occupancy_figure",
    "plant_bar_chart",
    "plot_top_view",
    "save_image",
    "show",
    "skeleton_figure",
    "summary_table",
    "to_png",
    "truth_table",
]

backend()
