"""laiflow-poisson: leaf-area estimators from surface meshes (a laiflow plugin).

Stages (entry-point group ``laiflow.stages``): ``area.poisson_mesh`` and
``area.ball_pivoting``. Geometry: :mod:`laiflow_poisson.mesh`,
:mod:`laiflow_poisson.normals`.
"""

__version__ = "0.1.0"
