laiflow: 1
name: paper-large
description: the default flow (laiflow, not paper - the name is older) for large clouds (millions of points) - voxel-grid downsampling first, every input row labelled at the end
stages:
  - type: voxel.downsample
    # one point per measured spacing (duplicates and over-dense patches merged); no point budget:
    # a fixed budget for the whole cloud left a 200-plant plot 3 k points a plant, where the
    # leaves of neighbours merge (docs/method.md, Plants at field scale)
    size_spacing: 1.0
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
