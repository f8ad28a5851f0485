laiflow: 1
name: paper-large
description: the default flow (laiflow, not paper - the name is older) for large clouds (millions of points) - voxel-grid downsampling first, every input row labelled at the end
stages:
  - type: voxel.downsample
    size_spacing: 1.0
    max_points: 600000
  - type: ground.ransac_plane
  - type: denoise.statistical_outlier
  - type: scale.plant_height
  - type: cluster.euclidean
  - type: skeleton.level_set
  - type: segment.skf
  - type: plants.stems
  - type: plants.whorl
  - type: area.leaf_surface
  - type: projected.occupancy_grid
  - type: lai.ratio
  - type: traits.leaf
  - type: traits.plant
  - type: uncertainty.split_half
