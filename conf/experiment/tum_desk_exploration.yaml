# @package _global_
# tum_desk's exploration variant: the clicks of frame 0, scored on the second half of the run
# (paper Sec. IV-D's protocol). On fr1/xyz every labelled object is already in view in frame 0
# (the camera only translates by ~0.5 m), so the "instances not seen at click time" subset is
# empty; what this variant measures is how labels hold up far (in time and view) from the clicks.
#   ffusion eval experiment=tum_desk_exploration
defaults:
  - tum_desk

eval:
  name: tum_desk_exploration
  start_fraction: 0.5
  scenes:
    - {name: tum-desk-second-half}
