laiflow: 1
name: compare-area
description: the paper flow with every leaf-area estimator side by side after segmentation - SOM (primary), flattened Delaunay, allometric L x W x 0.75 and trimmed screened Poisson (needs the plugin laiflow-poisson); each lands in result.json under estimators
stages:
  - type: ground.ransac_plane
  - type: denoise.statistical_outlier
  - type: scale.plant_height
  - type: cluster.euclidean
  - type: skeleton.level_set
  - type: segment.skf
  - type: plants.stems
  - {type: area.som, id: som, primary: true}
  - {type: area.flattened_delaunay, id: flattened}
  - {type: area.allometric, id: allometric}
  - {type: area.poisson_mesh, id: poisson}
  - type: projected.occupancy_grid
  - type: lai.ratio
  - type: traits.leaf
  - type: traits.plant
