"""What the trackers share (``ffframework.trackers.base``): the prediction and the map copy."""

import pytest
import torch
from room_scene import look_pose
from torch import nn

from ffframework.plugins import registry
from ffframework.trackers.base import constant_velocity_prediction, with_sample_counts


def test_constant_velocity_extrapolates_in_time():
    a = look_pose(0, 0, 0)
    b = look_pose(0.1, 0, 0)
    pred = constant_velocity_prediction([(0, 0.0, a), (1, 1.0, b)], 2.0)
    assert torch.allclose(pred, look_pose(0.2, 0, 0), atol=1e-5)
    turn = constant_velocity_prediction([(0, 0.0, a), (1, 1.0, look_pose(0, 0, 0, yaw_deg=2))], 2.0)
    assert torch.allclose(turn, look_pose(0, 0, 0, yaw_deg=4), atol=1e-5)
    # a dropped frame in between: twice the step
    pred3 = constant_velocity_prediction([(0, 0.0, a), (1, 1.0, b)], 3.0)
    assert torch.allclose(pred3[:3, 3], torch.tensor([0.3, 0.0, 0.0]), atol=1e-4)
    assert torch.equal(constant_velocity_prediction([(0, 0.0, a)], 5.0), a)


def test_tracker_sample_counts_go_on_the_copy_and_undeclared_ones_are_an_error():
    renderer = registry.build_by_name(
        "renderer", "latent", {"n_coarse": 8, "n_fine": 4}, feature_dim=0, latent_dim=0
    )
    assert with_sample_counts(renderer, 16, None) is renderer
    assert (renderer.n_coarse, renderer.n_fine) == (16, 4)
    with pytest.raises(ValueError, match="n_fine must be >= 0"):
        with_sample_counts(renderer, None, -1)
    with pytest.raises(ValueError, match="has no n_coarse"):
        with_sample_counts(nn.Identity(), 8, None)
    assert isinstance(with_sample_counts(nn.Identity(), None, None), nn.Identity)
