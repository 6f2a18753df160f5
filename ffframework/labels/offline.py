"""``ffusion label map=PATH clicks=FILE``: relabel a saved map offline, without SLAM.

``ffusion label map=PATH ui=web`` serves the click-to-label web page on the map
instead (:class:`ffframework.ui.map_session.MapSession`, ``docs/ui.md``): each
click is added and trained by the same functions (:func:`add_clicks`,
:func:`train_semantic_head`); with ``clicks=FILE`` as well, the file's clicks are
trained in first.

The map's geometry and features stay as they are; only the semantic head of the
scene network learns. Each click is a ray through its pixel from the frame's saved
pose; the rendered logits ``S^ = sum_i w_i s_i`` (paper Eq. 1) are trained with
cross-entropy at the clicks (the paper's semantic loss, Sec. IV) for ``steps``
Adam steps with every other parameter frozen. As in the online system, every new
class name defines a new class (one click per class suffices); clicks of a class
the map already knows add to it. ``replace=true`` forgets the map's classes and
clicks first (the head restarts from a seeded initialisation).

Writes into the output directory: ``segmentations/`` (per requested frame:
``labels_<frame>.png`` class ids, 255 = no class; ``segmentation_<frame>.png``
class colours; ``overlay_<frame>.png`` over the keyframe image when the frame is a
keyframe), the labelled ``mesh.ply``/``points.ply`` (:mod:`ffframework.viz.export`),
the relabelled ``map.pt`` and ``label.json``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from ffframework.datasets.clicks import Click
from ffframework.interfaces import SceneNetwork
from ffframework.mapfile.saved import SavedMap

log = logging.getLogger(__name__)

__all__ = [
    "RelabelSettings",
    "semantic_parameters",
    "add_clicks",
    "reset_classes",
    "train_semantic_head",
    "segment_frames",
    "write_segmentations",
    "relabel",
]


@dataclass
class RelabelSettings:
    """Training of the semantic head (``conf/label.yaml``).

    Attributes:
        steps: Adam steps.
        lr: Adam learning rate.
        weight_decay: Adam weight decay of the head.
        patch_radius: Also supervise the pixels within this many pixels of each click
            (0 = the clicked pixel only, as in the paper).
        replace: Forget the map's classes and clicks before adding the new clicks.
    """

    steps: int = 300
    lr: float = 0.01
    weight_decay: float = 0.0
    patch_radius: int = 0
    replace: bool = False


def semantic_parameters(scene: SceneNetwork) -> list[nn.Parameter]:
    """The parameters of the scene's semantic head (``scene.semantic_parameters()``).

    Raises:
        ValueError: The network declares no semantic head, or one without parameters.
    """
    try:
        params = list(scene.semantic_parameters())
    except NotImplementedError as exc:
        raise ValueError(f"cannot relabel this map: {exc}") from exc
    if not params:
        raise ValueError(f"{type(scene).__name__}.semantic_parameters() returned no parameters")
    return params


def reset_classes(m: SavedMap, seed: int = 0) -> None:
    """Drop every class and click of ``m``; re-initialise the semantic head (seeded).

    The scene is rebuilt from the map's config (which starts without classes) and
    given the saved weights, then the semantic parameters are re-drawn like a fresh
    ``nn.Linear``.
    """
    from ffframework.mapfile.saved import build_modules

    fresh, _ = build_modules(m.cfg, int(m.data["feature_dim"]), int(m.data["scene_feature_dim"]))
    fresh.load_state_dict(m.scene.state_dict())
    gen = torch.Generator().manual_seed(int(seed))
    with torch.no_grad():
        params = semantic_parameters(fresh)
        fan_in = max((p.shape[-1] for p in params if p.ndim == 2), default=1)
        bound = 1.0 / math.sqrt(fan_in)
        for p in params:
            p.copy_((torch.rand(p.shape, generator=gen) * 2 - 1) * bound)
    device = next(iter(m.scene.parameters())).device
    m.scene = fresh.to(device).eval()
    for p in m.scene.parameters():
        p.requires_grad_(False)
    m.class_names = []
    m.clicks = []


def add_clicks(m: SavedMap, clicks: Sequence[Click]) -> list[int]:
    """Add clicks to ``m``: a new class name grows the semantic head by one class.

    Returns:
        The class id of each click.

    Raises:
        ValueError: A click on a frame the map has no pose for, or outside the image.
    """
    ids = []
    for c in clicks:
        try:
            m.pose_of(int(c.frame))
        except KeyError as exc:
            raise ValueError(f"click {c.cls!r} on frame {c.frame}: {exc.args[0]}") from None
        K = _intrinsics_of(m, int(c.frame))
        if not (0 <= c.u < K.width and 0 <= c.v < K.height):
            raise ValueError(
                f"click {c.cls!r} at (u={c.u}, v={c.v}) on frame {c.frame} lies outside the "
                f"{K.width}x{K.height} image"
            )
        if c.cls not in m.class_names:
            m.class_names.append(c.cls)
        cid = m.class_names.index(c.cls)
        while int(getattr(m.scene, "num_classes", 0)) <= cid:
            m.scene.add_class()
        m.clicks.append({"frame": int(c.frame), "u": float(c.u), "v": float(c.v), "class": c.cls})
        ids.append(cid)
    return ids


def _intrinsics_of(m: SavedMap, frame: int):
    kf = m.keyframe_of(frame)
    return kf.intrinsics if kf is not None else m.intrinsics


def _click_rays(m: SavedMap, patch_radius: int, device: torch.device) -> tuple[Any, Tensor, Tensor]:
    """Rays, ``(N,)`` depth hints and ``(N,)`` labels of every click (and its patch)."""
    from ffframework.geometry import generate_rays, pixel_index

    uv, poses, intr, hints, labels = [], [], [], [], []
    offsets = [
        (du, dv)
        for dv in range(-patch_radius, patch_radius + 1)
        for du in range(-patch_radius, patch_radius + 1)
    ]
    for c in m.clicks:
        f = int(c["frame"])
        K = _intrinsics_of(m, f)
        kf = m.keyframe_of(f)
        pose = m.pose_of(f)
        cid = m.class_names.index(str(c["class"]))
        for du, dv in offsets:
            u, v = float(c["u"]) + du, float(c["v"]) + dv
            if not (0 <= u < K.width and 0 <= v < K.height):
                continue
            uv.append([u, v])
            poses.append(pose)
            intr.append(K.to_tensor())
            hints.append(float(kf.depth[pixel_index(v), pixel_index(u)]) if kf is not None else 0.0)
            labels.append(cid)
    if not uv:
        raise ValueError("no clicks to train the semantic head on")
    rays = generate_rays(
        torch.tensor(uv, dtype=torch.float32, device=device),
        torch.stack(intr).to(device),
        torch.stack(poses).to(device=device, dtype=torch.float32),
    )
    return (
        rays,
        torch.tensor(hints, dtype=torch.float32, device=device),
        torch.tensor(labels, dtype=torch.long, device=device),
    )


class TrainingCancelled(RuntimeError):
    """``should_stop`` asked :func:`train_semantic_head` to stop; the map is left half-trained."""


def train_semantic_head(
    m: SavedMap,
    settings: RelabelSettings,
    seed: int = 0,
    should_stop: Callable[[], bool] | None = None,
) -> list[float]:
    """Train only the semantic head on the map's clicks.

    Args:
        m: The map; its scene's semantic head is trained in place.
        settings: Steps, learning rate, patch radius.
        seed: Seed of the ray sampling.
        should_stop: Checked before every step; when it returns True, training stops
            at once (a Ctrl-C must not wait for the remaining steps).

    Returns:
        The loss of every step.

    Raises:
        TrainingCancelled: ``should_stop`` returned True.
    """
    from ffframework.renderers.losses import semantic_loss

    if not m.clicks:
        raise ValueError("no clicks: give a click file with at least one {frame, u, v, class}")
    if settings.steps < 0:
        raise ValueError(f"steps must be >= 0, got {settings.steps}")
    scene, renderer = m.scene, m.renderer
    device = next(iter(scene.parameters())).device
    params = semantic_parameters(scene)
    for p in scene.parameters():
        p.requires_grad_(False)
    for p in renderer.parameters():
        p.requires_grad_(False)
    for p in params:
        p.requires_grad_(True)
    rays, hints, labels = _click_rays(m, settings.patch_radius, device)
    opt = torch.optim.Adam(params, lr=settings.lr, weight_decay=settings.weight_decay)
    gen = torch.Generator(device=device).manual_seed(int(seed))
    scene.train()
    renderer.train()
    losses: list[float] = []
    try:
        for step in range(settings.steps):
            if should_stop is not None and should_stop():
                raise TrainingCancelled(f"training stopped at step {step} of {settings.steps}")
            out = renderer(scene, rays, m.near, m.far, hints, features=False, generator=gen)
            if out.semantics is None:
                raise ValueError(
                    "the renderer returned no semantics; the scene has no semantic head"
                )
            loss = semantic_loss(out.semantics, labels)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"semantic loss became {loss.item()} at step {step}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
    finally:
        scene.eval()
        renderer.eval()
        for p in params:
            p.requires_grad_(False)
    return losses


@torch.no_grad()
def segment_frames(m: SavedMap, frames: Sequence[int], downscale: int = 2) -> dict[int, np.ndarray]:
    """``{frame: (h, w) int64 class ids}`` (``-1`` = no class) rendered from the map."""
    from ffframework.viz.render import render_view

    if downscale < 1:
        raise ValueError(f"render_downscale must be >= 1, got {downscale}")
    out = {}
    c = len(m.class_names)
    for f in frames:
        K = _intrinsics_of(m, int(f))
        small = K.scaled(max(1, K.width // downscale), max(1, K.height // downscale))
        r = render_view(m.scene, m.renderer, small, m.pose_of(int(f)), m.near, m.far)
        sem = r.get("semantics")
        if sem is None or c == 0 or sem.shape[-1] == 0:
            out[int(f)] = np.full((small.height, small.width), -1, dtype=np.int64)
        else:
            out[int(f)] = sem[..., :c].argmax(dim=-1).numpy().astype(np.int64)
    return out


def write_segmentations(
    out_dir: str | Path,
    segs: dict[int, np.ndarray],
    m: SavedMap,
    class_names: Sequence[str] | None = None,
) -> list[Path]:
    """Write label, colour and (for keyframes) overlay PNGs; returns the label PNG paths.

    ``class_names`` is the list the ids index (default: the map's; text queries add theirs).
    """
    from PIL import Image

    from ffframework.viz.palette import blend_overlay, colourise_labels

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c = len(m.class_names if class_names is None else class_names)
    paths = []
    for f, seg in sorted(segs.items()):
        ids = np.where(seg < 0, 255 if c < 255 else 65535, seg)
        ids = ids.astype(np.uint8 if c < 255 else np.uint16)
        p = out / f"labels_{f:06d}.png"
        Image.fromarray(ids).save(p)
        paths.append(p)
        colour = colourise_labels(seg, c)
        Image.fromarray(colour).save(out / f"segmentation_{f:06d}.png")
        kf = m.keyframe_of(f)
        if kf is not None:
            rgb = Image.fromarray(kf.rgb.numpy()).resize(
                (seg.shape[1], seg.shape[0]), Image.BILINEAR
            )
            blend = blend_overlay(np.asarray(rgb), seg, 0.5)  # no class: the image as it is
            Image.fromarray(blend).save(out / f"overlay_{f:06d}.png")
    return paths


def relabel(
    m: SavedMap, clicks: Sequence[Click], settings: RelabelSettings | None = None, seed: int = 0
) -> dict[str, Any]:
    """Add ``clicks`` to ``m`` and train its semantic head (``m`` is updated in place).

    Returns:
        ``{"class_names", "clicks", "losses"}``.
    """
    settings = settings or RelabelSettings()
    torch.manual_seed(int(seed))
    if settings.replace:
        reset_classes(m, seed)
    add_clicks(m, clicks)
    losses = train_semantic_head(m, settings, seed)
    return {"class_names": list(m.class_names), "clicks": list(m.clicks), "losses": losses}
