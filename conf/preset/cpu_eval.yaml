# @package _global_
# The CPU evaluation protocol of docs/results.md ("Protocols"): the system every
# `ffusion eval` number there was measured with, sized for a 2-core CPU. On top of the run
# defaults: iMAP tracking by gradient descent (30 iterations of 200 pixels, 16 + 8 samples),
# 10 mapping steps of 200 rays per frame over a 4-frame window after a 300-step bootstrap,
# 50 feature rays per frame, a keyframe every 4th frame, one torch thread:
#   ffusion eval experiment=coverage preset=cpu_eval frontend.scale=2 seed=0
defaults:
  - override /tracker: imap
  - override /keyframe: every_n

tracker:
  n_pixels: 200
  iterations: 30
  lr: 0.01
  n_coarse: 16
  n_fine: 8
keyframe:
  n: 4
mapper:
  window: 4
  rays_per_frame: 200
  iterations: 10
  bootstrap_iterations: 300
  feature_rays_per_frame: 50
  feature_weight: 10
scene:
  hidden_dim: 128
threads: 1
