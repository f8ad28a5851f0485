laiflow: 1
name: laiflow
description: the paper's stages with laiflow's own leaf area (area.leaf_surface - the outline's width over a fitted leaf surface, within a few % on truth-labelled leaves; docs/method.md compares it with the paper's SOM) - RANSAC soil, outliers, Eq. 8 scale, Euclidean clusters, skeleton, SKF leaves, stems, the whorl (rolled top leaves in the stem column, flagged whorl), leaf-surface area, projected occupancy grid, LAI, traits, an interval for every leaf area (split-half)
stages:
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
