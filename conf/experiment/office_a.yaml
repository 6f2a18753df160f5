# @package _global_
# Real data with dense labels of our own: SUN3D office-a as 3DMatch ships it
# (../shared/data/sun3d-office-a, 50 frames, ids 935-984, the reconstruction's poses), every
# 5th frame labelled by ray casting a hand-labelled TSDF mesh (docs/results.md, "office_a");
# the labels are generated into the cache at first use (about 20 s).
# Four identical green chairs: one click on one of them, the others (one of them first seen
# 25 frames after the clicks) are scored as `unclicked` and `unseen` subsets.
# Frames resized to 320x240, all 50 used; clicks at 320x240, one per class on frame 0 (id
# 935), each on the labelled pixel with valid depth farthest from its class boundary.
#   ffusion eval experiment=office_a
defaults:
  - override /dataset: office_a

dataset:
  path: ${oc.env:FFUSION_SHARED_DATA,../shared/data}/sun3d-office-a
  resize: [320, 240]

clicks:
  - {frame: 0, u: 248.5, v: 188.5, class: floor}
  - {frame: 0, u: 89.5, v: 106.5, class: desk}
  - {frame: 0, u: 144.5, v: 60.5, class: partition}
  - {frame: 0, u: 248.5, v: 34.5, class: wall}
  - {frame: 0, u: 174.5, v: 128.5, class: chair}
  - {frame: 0, u: 237.5, v: 114.5, class: bin}
  - {frame: 0, u: 8.5, v: 227.5, class: sofa}

eval:
  name: office_a
  methods: [fused, feature_knn_2d, voxel_fusion, ilabel]
  count: 9            # the 9 labelled frames after the clicks' (ids 940, 945, ..., 980)
  unseen: true        # the chair first seen at frame 960
  unclicked: true     # the three chairs not clicked
  # the room (floor, desk, walls, partitions: the class file's planes and boxes of them)
  # is neither unseen nor unclicked
  background_instances: [0, 1, 2, 3, 8, 9, 10, 11, 12, 13, 14]
  scenes:
    - {name: office-a}
