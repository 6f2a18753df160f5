"""Full-frame rendering in chunks (evaluation and visualisation).

The chunked loop is :func:`ffframework.renderers.readout.render_frame`; this module adds
the call styles and the default geometry-only renderer.
"""

from __future__ import annotations

from typing import Any

from torch import Tensor

from ffframework.interfaces import Intrinsics, Renderer, SceneNetwork
from ffframework.renderers.latent import LatentRenderer
from ffframework.renderers.readout import render_frame


def render_image(
    scene: SceneNetwork | Renderer,
    intrinsics: Intrinsics | SceneNetwork,
    pose: Tensor | Intrinsics,
    near: float | Tensor,
    far: float,
    chunk: int = 4096,
    *args: Any,
    renderer: Renderer | None = None,
    size: tuple[int, int] | None = None,
    depth: Tensor | None = None,
    features: bool = True,
) -> dict[str, Tensor]:
    """Render every pixel of a view, without gradients, in eval mode (deterministic samples).

    Call as ``render_image(scene, intrinsics, pose, near, far, chunk, renderer=r)`` or,
    equivalently, ``render_image(r, scene, intrinsics, pose, near, far, chunk)`` (or
    ``r.render_image(scene, intrinsics, pose, near, far)``). Without a renderer a
    :class:`~ffframework.renderers.latent.LatentRenderer` with ``k = 0`` is used: depth,
    semantics, colour and the raw rendered ``latent``, but no decoded ``feature``.

    Args:
        scene: The scene network.
        intrinsics: Camera intrinsics of the full-resolution image.
        pose: ``(4, 4)`` camera-to-world pose.
        near: Near bound, metres.
        far: Far bound, metres.
        chunk: Rays per renderer call.
        *args: Only for the renderer-first call style (its ``chunk``).
        renderer: The renderer to use.
        size: Optional ``(W, H)`` output resolution (e.g. the feature-map size); the
            intrinsics are rescaled pixel-centre exactly.
        depth: Optional ``(H, W)`` measured depth at the output resolution, for
            depth-guided sampling.
        features: Render the latent / decoded features.

    Returns:
        ``depth (H, W)``, ``depth_var (H, W)``, ``acc (H, W)`` and, when present,
        ``latent (H, W, F)``, ``feature (H, W, k)``, ``semantics (H, W, C)``, ``colour (H, W, 3)``;
        all on the pose's device.
    """
    if isinstance(
        scene, Renderer
    ):  # render_image(renderer, scene, intrinsics, pose, near, far, chunk)
        rest = (near, far, chunk, *args)
        renderer, scene, intrinsics, pose, near, far = (
            scene,
            intrinsics,
            pose,
            rest[0],
            rest[1],
            rest[2],
        )
        chunk = rest[3] if len(rest) > 3 else 4096
    elif args:
        raise TypeError(f"render_image: unexpected positional arguments {args!r}")
    if renderer is None:
        device = pose.device if isinstance(pose, Tensor) else None
        renderer = LatentRenderer(
            feature_dim=0, latent_dim=int(getattr(scene, "latent_dim", 0))
        ).to(device)
    return render_frame(
        renderer,
        scene,
        intrinsics,
        pose,
        near,
        far,
        chunk,
        size=size,
        depth=depth,
        features=features,
    )
