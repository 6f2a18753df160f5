# ffusion eval: one-click open-set labelling experiments (docs/labelling.md, docs/results.md).
# The system is the one of `ffusion run` (conf/run.yaml), in lockstep mode; an
# experiment (conf/experiment/*.yaml) sets the scenes and protocol:
#   ffusion eval experiment=coverage
#   ffusion eval -m experiment=coverage frontend=efficientnet_lite0,dinov2_s14 seed=0,1,2 hydra/launcher=joblib
#   ffusion eval dataset=threedmatch dataset.path=DIR dataset.labels=LDIR clicks=FILE
# The schema (ffframework/config/run.py: EvalRunConfig) is the run's plus `eval`. It must
# come after `run` (a schema can only be merged into its base class) and keeps the run's
# values because they are the schema's own defaults; run.yaml sets only component
# options, which the schema leaves open (tests/unit/config/test_run_schema.py checks it).
defaults:
  - run
  - eval_schema
  - _self_
  - experiment: null

mode: lockstep
progress: true        # a progress bar per scene and method (frames, tracking / mapping rates)
save_map: false
clicks: null          # click file / inline list; null: the dataset's clicks.json (synthetic scenes)
queries: clicks       # clicks | text (the fused map queried by class names: frontend=clip) | both

eval:
  name: custom
  # fused system, the 2D baseline (raw, the paper's; and on centred features), the colour-only
  # field (+ no_features: geometry only)
  methods: [fused, feature_knn_2d, feature_knn_2d_centred, ilabel]
  heads: [feature_nn, semantic_mlp, feature_cosine]  # label heads read out of the same fused map
  frontends: null     # null: the selected `frontend`; or a list of front-end names
  scenes: null        # list of {name, dataset: {overrides of the dataset config}, clicks?}; null: `dataset`
  clicks_at: null     # give every click at this frame (null: when its frame arrives)
  frames: null        # explicit scored frames; null: an even spread of the labelled frames
  fraction: 0.05      # share of labelled frames scored (the paper annotated ~5%)
  count: null         # number of scored frames instead of `fraction`
  min_frames: 3
  start_fraction: 0.0 # score only frames after this share of the sequence (exploration: 0.5)
  exclude_click_frames: true
  label_names: null   # {label id: class name} when the labels folder has no classes.json
  part: null          # specialization: {parent, class, part_values, frame, at | at_fraction, click?}
  unseen: false       # also score the instances that were not visible at click time
  unclicked: false    # also score the instances of clicked classes that were not clicked
  background_instances: [0]  # instance ids that are not objects (not counted as unseen)
  ilabel_overrides: {features: false, scene: {colour: true}}
  overlays: 3         # overlay PNGs per scene
  poses: estimated    # estimated (the SLAM system tracks) | gt (oracle poses: labelling without tracking error)
  chunk: 4096         # rays per render call
  text_threshold: -1.0  # queries=text: cosine below which a pixel gets no class (-1: argmax)
  out: null           # output folder (null: the Hydra run directory)

hydra:
  job:
    name: eval
