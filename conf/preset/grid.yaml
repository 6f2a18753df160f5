# @package _global_
# The map with local capacity (docs/neural_field.md, "A map with local capacity"): a
# multi-resolution hash grid holding the field and a tiny decoder, in place of the MLP.
# conf/run.yaml sizes the MLP (scene.hidden_dim: 128); the grid's decoder is at most 64
# wide, so this preset sets its width back to the grid's own:
#   ffusion run preset=grid
defaults:
  - override /scene: grid

scene:
  hidden_dim: 64
