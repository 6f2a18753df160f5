# @package mesh
# Mesh extraction (mesh.ply), shared by `ffusion export` and `ffusion label` (their
# defaults lists). The settings class: ffframework.viz.export.MeshSettings.
enabled: true
method: density       # density: marching cubes on the density field
                      # rendered_depth: TSDF (open3d) of the map's rendered depth at the
                      #   keyframes, then marching cubes; cleaner for blurry maps
resolution: 128       # grid cells along the longest side of the box
level_from: surface   # surface: iso-level = density the map gives observed surfaces
                      # occupancy: where 1 - exp(-density * delta) = iso
surface_quantile: 0.5 # quantile of the density at the keyframes' depth points (surface)
iso: 0.5              # occupancy at the surface (occupancy)
delta: null           # metres; null = the voxel size (occupancy)
level: null           # explicit density iso-level (overrides the above)
bounds: null          # [[xmin,ymin,zmin],[xmax,ymax,zmax]]; null = keyframe depth box
margin: 0.05          # metres around the automatic box
cull: surface         # surface: drop triangles farther than surface_band from every
                      #   measured keyframe depth point (floaters, unseen space)
                      # frustum: drop triangles outside every keyframe frustum; none
surface_band: null    # metres; null = 3 voxels (at least 3 cm)
view_stride: 0        # rendered_depth: also fuse every n-th tracked frame (0 = keyframes only)
render_downscale: 1   # rendered_depth: render the views at 1/n resolution
colour: auto          # auto | labels | field | features | keyframes
