"""Camera tracking (config group ``tracker``): options ``imap``, ``rgbd_odometry``, ``hybrid``.

Options are registered through :mod:`ffframework.trackers.specs` (no torch import);
:mod:`base` holds what they share (the :class:`~ffframework.trackers.base.TrackingState`
they read, the constant-velocity prediction, the frozen map copy), :mod:`imap` the
paper's iMAP tracking and :mod:`odometry` the Open3D RGB-D odometry and the hybrid of
both. The SLAM package (:mod:`ffframework.slam`) drives them; they never import it.
See docs/slam.md.
"""
