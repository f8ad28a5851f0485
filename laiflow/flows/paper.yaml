laiflow: 1
name: paper
description: Zermas et al. 2017 as the paper describes it - RANSAC soil, outliers, Eq. 8 scale, Euclidean clusters, skeleton, SKF leaves, stems, the paper's SOM leaf area (a Kohonen lattice and its triangle sum, its border nodes moved to the leaf's border as in the paper's Fig. 9 - border=false gives the plain map, about 20 % short; docs/method.md), projected occupancy grid, LAI, traits
stages:
  - type: ground.ransac_plane
  - type: denoise.statistical_outlier
  - type: scale.plant_height
  - type: cluster.euclidean
  - type: skeleton.level_set
  - type: segment.skf
  - type: plants.stems
  - type: area.som
    border: true       # false: the plain map, its border nodes half a cell inside the outline (about 20 % short)
  - type: projected.occupancy_grid
  - type: lai.ratio
  - type: traits.leaf
  - type: traits.plant
