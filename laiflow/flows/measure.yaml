laiflow: 1
name: measure
description: leaves measured from a given segmentation - the leaf of every point from an integer column (--labels COLUMN, default leaf_id; negative is no leaf), plants from plant_id if present (else one plant), the soil from points a class column labels ground (else the lowest points along --up or +z); no RANSAC, clustering or segmentation; Eq. 8 scale, leaf-surface area (area.leaf_surface; --set or a copy of this flow with area.som measures the paper's SOM), projected occupancy grid, LAI, traits
stages:
  - type: ground.given_labels
  - type: segment.given_labels
  - type: scale.plant_height
  - type: plants.given_labels
  - type: area.leaf_surface
  - type: projected.occupancy_grid
  - type: lai.ratio
  - type: traits.leaf
  - type: traits.plant
  - type: uncertainty.split_half
    contact_scale: 0           # the given labels are taken as exact: the interval is the estimator's alone
