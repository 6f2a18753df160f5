# ffusion run: the online SLAM + feature-fusion system (docs/slam.md).
# Every key, its type, its default and what it means: ffframework/config/run.py
# (RunConfig; the mapper's block: ffframework/slam/mapper_config.py). A key that is
# not there, or a value of the wrong type, is an error. This file picks the components
# and sizes them for a CPU.
defaults:
  - run_schema
  - common
  - dataset: synthetic
  - frontend: efficientnet_lite0
  - encoder: off_axis
  - scene: imap_mlp
  - renderer: latent
  - tracker: rgbd_odometry
  - keyframe: imap
  - viz: rerun_save
  - _self_
  - preset: null     # preset=paper: the paper's configuration (conf/preset/paper.yaml)

# Sized for a 2-core CPU (docs/slam.md). The paper's network on a GPU:
#   scene.hidden_dim=256 renderer.n_coarse=32 renderer.n_fine=12 renderer.sampling=hierarchical
scene:
  hidden_dim: 128
renderer:
  # 8 + 4 samples per mapping ray (why: docs/results.md, "Ablations")
  n_coarse: 8
  n_fine: 4
  sampling: depth_guided   # fine samples in a band around the measured depth (hierarchical elsewhere)

hydra:
  job:
    name: run
