# @package _global_
# The paper's configuration, kept as it was published (Sec. 3, "Scene representation",
# "Latent rendering"; iMAP for tracking, keyframes and sampling): h = 256, off-axis
# encoding (Mip-NeRF 360, 21 directions, 10 octaves), 32 + 12 hierarchical samples,
# iMAP tracking by gradient descent against the map, L2 feature loss, a front-end
# feature map for every mapped frame, and a readout that renders every pixel with the
# map (holes included). Sized for a GPU (docs/benchmarks.md):
#   ffusion run preset=paper device=cuda
# The defaults of conf/run.yaml are the CPU-measured ones (docs/results.md, "Ablations").
defaults:
  - override /tracker: imap
  - override /encoder: off_axis
  - override /keyframe: imap

scene:
  hidden_dim: 256
encoder:
  tessellation: 2
  num_freqs: 10
renderer:
  n_coarse: 32
  n_fine: 12
  sampling: hierarchical
features_every: 1
segmentation:
  readout: full
  holes: map
  anchors: rendered
