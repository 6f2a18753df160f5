"""Volumetric rendering (config group ``renderer``): options ``latent`` and ``naive``.

Modules: :mod:`sampling` (stratified, hierarchical, depth-guided sample placement),
:mod:`compositing` (the paper's Eq. 1 weights), :mod:`base` (the shared
rendering pipeline), :mod:`latent` / :mod:`naive`, :mod:`losses`,
:mod:`image` (full-frame renders), :mod:`pixels` (chosen pixels of a frame: sampled,
rendered, their depth error) and :mod:`readout` (whole views read out for labelling).
"""
