# Hand-made class file of the office_a labels (SUN3D office-a as 3DMatch ships it, frames
# 935-984; world = the 3DMatch reconstruction's frame, y up, metres; x grows to the left
# of the cubicles as seen from the camera). How it is used:
# ffframework/datasets/mesh_labels/vertex_labels.py.
# Planes: hand estimates refined by RANSAC (floor, desk tops, the wall right of the cubicles; the carpet and the desk
# tops are rough in the mesh, hence the wide tolerances). Boxes: the cubicle panels, their
# frames and posts, the wall and the recycling bin (each merges with the others into one
# component through the frames). Objects: the connected component through a seed point,
# the mesh point under a pixel of a frame (frame, u, v at 640x480) picked on rendered views
# of the components. The black bin beside the recycling bin has no depth (not labelled).
classes: {1: floor, 2: desk, 3: partition, 4: wall, 5: chair, 6: bin, 7: sofa}
fill_below: 200
planes:
  - {class: floor, normal: [0, 1, 0], offset: 0.40, region: [[-4, -0.6, -1], [3, -0.2, 3.5]], tol: 0.035, search: 0.08, max_angle_deg: 50, clear: 0.04}
  - {class: desk, normal: [0, 1, 0], offset: -0.30, region: [[-2, 0.2, 1.5], [1.5, 0.4, 3]], tol: 0.04, search: 0.06, max_angle_deg: 60}
  # the wall right of the cubicles (behind the bins)
  - {class: wall, normal: [0, 0, 1], offset: -2.70, region: [[-3.5, -0.4, 2.4], [-1.95, 2.0, 3.0]], tol: 0.04, search: 0.1}
objects:
  - {name: chair_right, class: chair, seed: [-1.431, 0.015, 1.348]}   # frame 965 (554, 343)
  - {name: chair_white, class: chair, seed: [0.56, 0.162, 1.731]}     # frame 965 (163, 260)
  - {name: chair_middle, class: chair, seed: [-0.412, 0.037, 1.615]}  # frame 965 (330, 300)
  # the sofa in two pieces: its arm and back, frame 965 (189, 427); its seat, (90, 413)
  - {name: sofa, class: sofa, seed: [[-0.491, 0.392, -0.084], [0.069, 0.1, 0.342]]}
boxes:
  - {name: wall_right, class: wall, min: [-3.5, -0.4, 2.55], max: [-1.95, 2.0, 3.0]}
  - {name: wall_top, class: wall, min: [-1.95, 1.3, 2.55], max: [2.0, 2.0, 3.0]}
  - {name: partition_back, class: partition, min: [-1.95, -0.37, 2.55], max: [2.0, 1.3, 2.9]}
  - {name: partition_right, class: partition, min: [-1.97, -0.37, 1.4], max: [-1.79, 1.3, 2.5]}
  - {name: partition_post, class: partition, min: [-0.92, -0.37, 1.4], max: [-0.74, 1.3, 2.5]}
  - {name: partition_centre, class: partition, min: [0.12, -0.37, 1.4], max: [0.40, 1.3, 2.5]}
  - {name: partition_left, class: partition, min: [1.15, -0.37, 1.4], max: [1.40, 1.3, 2.5]}
  - {name: bin, class: bin, min: [-2.82, -0.37, 2.3], max: [-2.2, 0.76, 2.82]}
  # the chair at the left edge of the late frames, in pieces in the mesh
  - {name: chair_left, class: chair, min: [1.40, -0.37, 1.45], max: [2.0, 0.6, 2.2]}
