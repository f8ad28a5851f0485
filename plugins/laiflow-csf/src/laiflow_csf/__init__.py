"""laiflow-csf: the cloth-simulation ground filter (Zhang et al. 2016) as a laiflow stage.

Stage (entry-point group ``laiflow.stages``): ``ground.csf``. Geometry:
:func:`laiflow_csf.cloth.cloth_ground`.
"""

__version__ = "0.1.0"
