laiflow: 1
name: paper
description: Zermas et al. 2017 as the paper describes it - RANSAC soil, outliers, Eq. 8 scale, Euclidean clusters, skeleton, SKF leaves, stems, the paper's SOM leaf area (a plain Kohonen lattice and its triangle sum, no corrections; about 20 % short, see docs/method.md), projected occupancy grid, LAI, traits
stages:
  - type: ground.ransac_plane
  - type: denoise.statistical_outlier
  - type: scale.plant_height
  - type: cluster.euclidean
  - type: skeleton.level_set
  - type: segment.skf
  - type: plants.stems
  - type: area.som
  - type: projected.occupancy_grid
  - type: lai.ratio
  - type: traits.leaf
  - type: traits.plant
