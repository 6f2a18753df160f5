# @package _global_
# A smaller map for real time on a 2-core CPU (docs/benchmarks.md, the `slam` section):
# a 64-wide MLP with a Fourier encoding, fewer mapping rays, steps and window frames.
# With the default odometry tracker it reaches >= 15 Hz tracking and >= 2 Hz mapping
# with EfficientNet-Lite0 features fused, at a cost in the map (label quality, fidelity):
#   ffusion run preset=fast mode=realtime
# `ffusion bench slam` runs its "fast" cases with this preset.
defaults:
  - override /encoder: fourier

encoder:
  num_freqs: 6
scene:
  hidden_dim: 64
mapper:
  iterations: 5
  rays_per_frame: 100
  feature_rays_per_frame: 50
  window: 3
  bootstrap_iterations: 200
