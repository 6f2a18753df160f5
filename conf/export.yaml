# ffusion export map=PATH [format=ply] [mesh.resolution=192] [points.source=mesh] ...
# Writes mesh.ply (marching cubes, per-vertex colour + `label`), points.ply (labelled
# point cloud), classes.json and export.json into the output directory.
defaults:
  - common
  - _self_
  - shared/mesh         # mesh.*: conf/shared/mesh.yaml (also used by `ffusion label`)
  - shared/points       # points.*: conf/shared/points.yaml

map: ???            # a saved map (map.pt written by `ffusion run`)
format: ply         # ply (binary, per-vertex `label` int property; -1 = no class)
out: null           # output folder; null = Hydra's output dir (outputs/export/<time>/)
chunk: 65536        # points per network query
