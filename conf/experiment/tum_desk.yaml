# @package _global_
# Real data with dense labels of our own: TUM RGB-D freiburg1/xyz (../shared/data/tum-fr1-xyz),
# every 20th frame labelled by ray casting a hand-labelled TSDF mesh (docs/results.md,
# "tum_desk"); the labels are generated into the cache at first use (about a minute).
# Frames resized to 320x240 and every 4th frame used (198 frames) for CPU compute; clicks
# are at 320x240, one per class on frame 0, each on the labelled pixel with valid depth farthest
# from its class boundary
# (floor and controller: a few edge pixels in frame 0, not clicked, so not scored).
#   ffusion eval experiment=tum_desk
defaults:
  - override /dataset: tum_desk

dataset:
  path: ${oc.env:FFUSION_SHARED_DATA,../shared/data}/tum-fr1-xyz
  resize: [320, 240]
  stride: 4

clicks:
  - {frame: 0, u: 99.5, v: 88.5, class: desk}
  - {frame: 0, u: 79.5, v: 18.5, class: wall}
  - {frame: 0, u: 196.5, v: 104.5, class: monitor}
  - {frame: 0, u: 237.5, v: 188.5, class: keyboard}
  - {frame: 0, u: 285.5, v: 172.5, class: mouse}
  - {frame: 0, u: 40.5, v: 148.5, class: book}
  - {frame: 0, u: 96.5, v: 128.5, class: phone}
  - {frame: 0, u: 104.5, v: 186.5, class: carton}
  - {frame: 0, u: 159.5, v: 153.5, class: cup}
  - {frame: 0, u: 131.5, v: 167.5, class: pens}
  - {frame: 0, u: 7.5, v: 18.5, class: chair}

eval:
  name: tum_desk
  methods: [fused, feature_knn_2d, voxel_fusion, ilabel]
  count: 8            # 8 of the 40 labelled frames (ids 20, 120, ...), evenly spread
  scenes:
    - {name: tum-desk}
