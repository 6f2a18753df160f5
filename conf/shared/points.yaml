# @package points
# The labelled point cloud (points.ply), shared by `ffusion export` and `ffusion label`
# (their defaults lists). The settings class: ffframework.viz.export.PointSettings.
enabled: true
source: views         # views (rendered keyframe depth) | mesh (mesh vertices)
downscale: 4          # keyframes rendered at 1/downscale resolution
min_acc: 0.5          # keep pixels with accumulated opacity >= min_acc
max_points: 200000
colour: auto          # auto | labels | field | features | keyframes
