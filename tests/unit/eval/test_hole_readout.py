"""Pixels without measured depth read from the front-end (``segmentation.holes``)."""

from __future__ import annotations

from types import SimpleNamespace

import torch
from torch import nn

from ffframework.eval.frames import EvalFrames
from ffframework.eval.runner import _MapSnapshot, _readout, readout_settings
from ffframework.interfaces import FieldOutput, Frame, FrontEnd, Intrinsics, SceneNetwork
from ffframework.labels.heads import FeatureNNHead
from ffframework.labels.segment import refit_head
from ffframework.plugins.registry import build_by_name
from ffframework.slam.state import ClickRecord, Keyframe

INTR = Intrinsics(fx=20.0, fy=20.0, cx=8.0, cy=6.0, width=16, height=12)


class WallScene(SceneNetwork):
    """An opaque wall at z = 1.5 whose latent is the same everywhere (one class wins)."""

    latent_dim = 6

    def __init__(self):
        super().__init__()
        self.latent = nn.Parameter(torch.ones(6))
        self.num_classes = 0

    def forward(self, points, with_latent=True):
        density = 40.0 * torch.sigmoid((points[..., 2] - 1.5) / 0.01)
        return FieldOutput(density, self.latent.expand(*points.shape[:-1], 6), None)

    def add_class(self):
        raise NotImplementedError


class LeftRightFrontEnd(FrontEnd):
    """Feature +e0 on the left half of the image, +e1 on the right half (2 x 2 cells)."""

    feature_dim = 6
    ignore_border = (0, 0)

    def forward(self, rgb):
        out = torch.zeros(rgb.shape[0], 6, 2, 2)
        out[:, 0, :, 0] = 1.0
        out[:, 1, :, 1] = 1.0
        return out


def _system():
    scene = WallScene()
    renderer = build_by_name(
        "renderer", "latent", {"n_coarse": 8, "n_fine": 4}, feature_dim=6, latent_dim=6
    )
    pose = torch.eye(4)
    depth = torch.full((12, 16), 1.5)
    frontend = LeftRightFrontEnd()
    rgb = torch.rand(12, 16, 3)
    kf = Keyframe.from_frame(
        0, Frame(0, 0.0, rgb, depth, INTR), pose, frontend(rgb[None])[0], "cpu", fixed=True
    )
    clicks = [ClickRecord(0, 2.5, 6.5, "left", 0), ClickRecord(0, 13.5, 6.5, "right", 1)]
    state = SimpleNamespace(
        scene=scene,
        renderer=renderer,
        near=0.1,
        far=4.0,
        class_names=["left", "right"],
        active_clicks=lambda: [(c, kf) for c in clicks],
        keyframe_list=lambda: [kf],
        trajectory=lambda: ([3], [0.1], [pose]),
    )
    return SimpleNamespace(state=state, frontend=frontend, device=torch.device("cpu")), rgb


def test_holes_take_the_front_ends_nearest_click_and_surfaces_keep_the_map():
    system, rgb = _system()
    head = FeatureNNHead(feature_dim=6)
    refit_head(head, system.state, anchors="features")  # anchors e0 (left) and e1 (right)
    snap = _MapSnapshot(system.state.scene, system.state.renderer, {"nn": head}, ["left", "right"])
    frames = EvalFrames(["left", "right"], [3], {3: rgb}, {3: torch.full((12, 16), 1.5)})
    mapped = _readout(system, snap, frames, INTR, 4096, {"holes": "map"})["nn"][3]
    # the map's latent is the same everywhere, so one class covers the whole view
    (only,) = set(mapped.reshape(-1).tolist())
    # put the hole on the half whose front-end class is the other one
    hole_cols = slice(12, 16) if only == 0 else slice(0, 4)
    depth = torch.full((12, 16), 1.5)
    depth[:, hole_cols] = 0.0
    frames = EvalFrames(["left", "right"], [3], {3: rgb}, {3: depth})
    filled = _readout(system, snap, frames, INTR, 4096, {"holes": "front_end"})["nn"][3]
    assert (filled[:, 4:12] == only).all()  # pixels with depth keep the map's answer
    assert (filled[:, hole_cols] == 1 - only).all()  # the holes take the front-end's class
    # the fast readout does not render the holes at all, and gives the same labels
    fast = {"holes": "front_end", "readout": "fast", "band_samples": 1}
    quick = _readout(system, snap, frames, INTR, 4096, fast)["nn"][3]
    assert (quick[:, 4:12] == only).all() and (quick[:, hole_cols] == 1 - only).all()


def test_readout_settings_carry_holes_and_anchors():
    cfg = {"segmentation": {"readout": "fast", "band_samples": 2, "band": None, "hole_stride": 8}}
    cfg["segmentation"].update(anchors="auto", holes="front_end")
    got = readout_settings(cfg)
    assert got["holes"] == "front_end" and got["anchors"] == "auto" and "centre" not in got
    assert got["readout"] == "fast" and got["band_samples"] == 2 and got["hole_stride"] == 8
    assert readout_settings({}) == {}
