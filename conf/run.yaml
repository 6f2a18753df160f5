# ffusion run: the online SLAM + feature-fusion system (docs/slam.md).
defaults:
  - common
  - dataset: synthetic
  - frontend: efficientnet_lite0
  - encoder: off_axis
  - scene: imap_mlp
  - renderer: latent
  - tracker: imap
  - keyframe: imap
  - viz: rerun_save
  - _self_

mode: lockstep        # lockstep (every frame, fixed iterations, deterministic) | realtime
features: true        # false: geometry only (no front-end, k = 0)
latent_dim: null      # h of latent rendering; null = scene.hidden_dim
clicks: dataset       # dataset: the dataset's own clicks (synthetic scenes: one per class on
                      # frame 0) | a JSON/YAML click file {frame, u, v, class} | null
ui: none              # live click UI (none | web); settings in `web` below
resume: null          # map.pt of an earlier run to continue
save_map: true        # write map.pt
checkpoint:           # map.pt and trajectory.txt while the run goes on (resume= continues)
  every_s: 60           # at least this often, seconds (0: no time trigger)
  every_keyframes: 10   # and after every n-th new keyframe (0: no keyframe trigger)
max_frames: null      # stop after this frame index (null: the whole dataset)
threads: null         # torch threads in lockstep mode (null: torch's default)
progress: true        # rich progress bar
init_pose: identity   # pose of the first frame: identity | gt
map_every: 1          # lockstep: a mapping round every n-th frame (keyframes always)
near: 0.1             # rendering bounds, metres
far: 6.0

# Sized for a 2-core CPU (docs/slam.md). The paper's network on a GPU:
#   scene.hidden_dim=256 renderer.n_coarse=32 renderer.n_fine=12 renderer.sampling=hierarchical
scene:
  hidden_dim: 128
renderer:
  n_coarse: 16
  n_fine: 8
  sampling: depth_guided   # fine samples in a band around the measured depth (hierarchical elsewhere)

mapper:
  iterations: 10              # steps per mapping round (per frame in lockstep)
  bootstrap_iterations: 300   # steps on the first frame alone
  rays_per_frame: 200         # depth rays per window frame (full resolution, active sampling)
  feature_rays_per_frame: 100 # feature-map cells per window frame
  window: 5                   # current frame + 4 keyframes (iMAP: 3 by loss + newest + current)
  lr: 0.005                   # higher than iMAP's: a CPU affords few steps per frame
  pose_lr: 0.001
  depth_weight: 1.0
  feature_weight: 10.0         # the L2 feature loss is a per-channel mean: x10 fits G in the
                              # few hundred steps a CPU run has (docs/results.md)
  semantic_weight: 1.0
  colour_weight: 1.0          # only when the scene has a colour head
  grid: [8, 8]                # image active sampling regions
  uniform_fraction: 0.2
  backup_every: 10

realtime:
  fps: null             # null: the dataset's time stamps
  speed: 1.0            # replay speed-up
  tracking_threads: 1   # torch threads of the tracking thread
  mapping_threads: 1    # torch threads of the mapping thread

segmentation:         # after the run, with clicks: segment ~5% of the labelled frames
  enabled: true         # and score them into metrics.json (miou, per_class_iou, feature_knn_2d)
  head: feature_nn      # label head (docs/results.md: best of the three on the benchmarks)
  knn: true             # also score the feature_knn_2d baseline on the same frames and clicks
  fraction: 0.05        # share of labelled frames scored (the paper annotated ~5%)
  min_frames: 3

web:                  # ui=web (docs/ui.md)
  host: 127.0.0.1       # bind address (0.0.0.0: every interface)
  port: 8765            # 0 picks a free port
  allowed_hosts: []     # further names the page is opened by (Host check), e.g. [robot.local]
  token_file: null      # file holding the access token; else $FFUSION_WEB_TOKEN, else generated
  head: ${segmentation.head}  # label head of the overlays
  overlay_width: 160    # overlays are rendered at this width
  frame_delay_s: 0.0    # lockstep: pause after each frame so a person can click
  keep_open_s: 0.0      # serve the final map this long after the run (-1: until Ctrl-C)

hydra:
  job:
    name: run
