# Hand-made class file of the tum_desk labels (TUM RGB-D freiburg1/xyz, world = motion-capture
# frame, z up, metres). How it is used: ffframework/datasets/tum_desk/vertex_labels.py.
# Planes: hand estimates refined by RANSAC. Objects: the connected component through a seed
# point; each seed is the mesh point under a pixel of a frame (frame, u, v at 640x480) picked on
# rendered views of the components. Boxes: objects that merge with another component.
classes: {1: desk, 2: floor, 3: wall, 4: monitor, 5: keyboard, 6: mouse, 7: book, 8: phone,
          9: carton, 10: cup, 11: pens, 12: chair, 13: controller}
planes:
  # the desk top, and the layer of papers and cables on it (cut out, unlabelled); 8192 RANSAC
  # hypotheses: with 256 the fitted plane moved by mm with the mesh's vertex order, and with
  # it the cut (one fit joined the right monitor and the phone through a cable)
  - {class: desk, normal: [0, 0, 1], offset: -0.772, region: [[-1.3, -1.3, 0.6], [1.3, 2.6, 0.9]], clear: 0.02, hypotheses: 8192}
  - {class: floor, normal: [0, 0, 1], offset: -0.049, region: [[-3, -3, -0.2], [2, 3, 0.25]]}
  - {class: wall, normal: [1, 0, 0], offset: 2.23, region: [[-2.6, -3, 0.0], [-2.0, 3, 2.0]]}
objects:
  - {name: monitor_front, class: monitor, seed: [0.478, 0.941, 1.111]}  # frame 0 (440, 200)
  - {name: monitor_rear, class: monitor, seed: [0.065, 0.933, 1.208]}   # frame 0 (400, 80)
  - {name: monitor_right, class: monitor, seed: [0.479, 1.327, 1.022]}  # frame 0 (610, 230)
  - {name: keyboard, class: keyboard, seed: [0.71, 0.948, 0.808]}       # frame 0 (450, 390)
  - {name: book_stack, class: book, seed: [0.042, 0.046, 0.84]}         # frame 0 (80, 210)
  - {name: book_blue, class: book, seed: [0.39, 0.112, 0.807]}          # frame 0 (70, 300)
  - {name: phone, class: phone, seed: [0.341, 0.37, 0.846]}             # frame 0 (180, 270)
  - {name: carton, class: carton, seed: [0.711, 0.475, 0.922]}          # frame 0 (205, 365)
  - {name: chair, class: chair, seed: [-1.1, -0.427, 0.914]}            # frame 0 (40, 60)
  - {name: wall_back, class: wall, seed: [-1.75, -0.078, 0.818]}        # frame 0 (150, 40)
  - {name: controller, class: controller, seed: [0.853, 0.136, 0.806]}  # frame 450 (40, 370)
boxes:
  # merged with the front monitor's component (through cables and the monitor foot)
  - {name: cup, class: cup, min: [0.42, 0.64, 0.785], max: [0.60, 0.76, 0.92]}      # frame 0 (318, 315)
  - {name: pens, class: pens, min: [0.52, 0.52, 0.785], max: [0.64, 0.64, 1.0]}     # frame 0 (265, 340)
  # merged with the keyboard through its cable
  - {name: mouse, class: mouse, min: [0.53, 1.19, 0.785], max: [0.68, 1.31, 0.86]}  # frame 0 (570, 340)
