# ffusion label map=PATH clicks=FILE [frames=[0,30]] [train.steps=500] [train.replace=true]
# Relabels a saved map offline: adds the clicks (each new class name is a new class),
# trains only the semantic head, writes segmentations of the requested frames, the
# labelled mesh / point cloud and the relabelled map.pt into the output directory.
#
# ffusion label map=PATH text="mug,chair" [clicks=FILE] [text_threshold=0.2]
# Segments the map's views by text (a map fused with frontend=clip; docs/labelling.md):
# each phrase is a class, a pixel takes the best phrase whose cosine reaches
# text_threshold, the clicks' classes (if clicks are given, trained in first) elsewhere.
#
# ffusion label map=PATH ui=web [clicks=FILE]
# Serves the click-to-label web page on the map instead (docs/ui.md): every click is
# trained in with the `train` settings; Save map / Export mesh write map.pt and the
# labelled mesh into the output directory (the input map is never overwritten).
defaults:
  - common
  - _self_
  - shared/web          # web.* server settings of `ffusion run` (ffframework/config/run.py: WebConfig)
  - shared/mesh         # mesh.*: conf/shared/mesh.yaml (also used by `ffusion export`)
  - shared/points       # points.*: conf/shared/points.yaml

map: ???              # a saved map (map.pt written by `ffusion run`)
clicks: null          # JSON/YAML list of {frame, u, v, class}; frames need a pose in the map
                      # (required unless ui=web; with ui=web its clicks are trained in first)
text: null            # phrases "mug,chair" (or a list): open-vocabulary classes (frontend=clip maps)
text_threshold: 0.2   # cosine(decoded feature, phrase embedding) from which a pixel takes a phrase
text_weights: null    # CLIP checkpoint folder of the text tower; null = the map's frontend.weights
text_templates: null  # prompt templates, each with one {}; null = the map's frontend.templates
ui: none              # none | web: label in the browser; settings in `web` below
out: null             # output folder; null = Hydra's output dir (outputs/label/<time>/)
frames: null          # frames to segment; null = every keyframe of the map
render_downscale: 2   # segmentations at 1/render_downscale resolution
save_map: true        # write the relabelled map.pt
export: true          # write mesh.ply / points.ply with the new labels
chunk: 65536

web:                  # ui=web (docs/ui.md); overlays show the semantic head. host, port,
                      # allowed_hosts, token_file and overlay_width: as `ffusion run`'s
  keep_open_s: -1       # serve this many seconds (-1: until Ctrl-C)

train:
  steps: 300          # Adam steps on the semantic head (everything else frozen)
  lr: 0.01
  weight_decay: 0.0
  patch_radius: 0     # also supervise pixels within this radius of each click (0 = paper)
  replace: false      # forget the map's own classes and clicks first
