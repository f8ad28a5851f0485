laiflow: 1
name: compare-area
description: the default flow with every leaf-area estimator side by side after segmentation - leaf surface (primary), the paper's SOM as the paper flow runs it (border nodes on the leaf's border), as a plain map and with the fold correction too, flattened Delaunay, allometric L x W x 0.75 and trimmed screened Poisson (needs the plugin laiflow-poisson); each lands in result.json under estimators
stages:
  - type: ground.ransac_plane
  - type: denoise.statistical_outlier
  - type: scale.plant_height
  - type: cluster.euclidean
  - type: skeleton.level_set
  - type: segment.skf
  - type: plants.stems
  - type: plants.whorl
  - {type: area.leaf_surface, id: leaf_surface, primary: true}
  - {type: area.som, id: som}
  - {type: area.som, id: som_plain, border: false}
  - {type: area.som, id: som_corrected, border: true, unfold: true}
  - {type: area.flattened_delaunay, id: flattened}
  - {type: area.allometric, id: allometric}
  - {type: area.poisson_mesh, id: poisson}
  - type: projected.occupancy_grid
  - type: lai.ratio
  - type: traits.leaf
  - type: traits.plant
  - type: uncertainty.split_half
