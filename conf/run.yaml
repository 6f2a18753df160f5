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
  # 8 + 4 samples per mapping ray: measured against 16 + 8 (docs/results.md) at equal
  # mIoU on the demo scene and the shelf, for half the cost of a mapping step.
  n_coarse: 8
  n_fine: 4
  sampling: depth_guided   # fine samples in a band around the measured depth (hierarchical elsewhere)
  # G stays the paper's one linear layer (decoder_hidden: 0). renderer.decoder_hidden=256
  # (Linear -> ReLU -> Linear) wins 4 points on the real shelf but loses 1.6 on the demo and
  # makes the synthetic test scenes' scores fragile (docs/results.md, "Decoder, targets and
  # centring"): an option for real data, not the default.

hydra:
  job:
    name: run
