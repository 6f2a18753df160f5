"""The rendering pipeline shared by the latent and naive renderers.

For ``N`` rays the renderer

1. places ``n_coarse`` stratified samples between ``near`` and ``far`` and
   evaluates the scene network there (with gradients);
2. for ``sampling="hierarchical"`` draws ``n_fine`` more samples from the
   piecewise-constant pdf of the (detached) coarse weights, as iMAP does with
   32 + 12 samples (sample ``i``'s weight covers ``[t_{i-1}, t_i]``, where a
   density jump between two samples puts the surface); for
   ``sampling="depth_guided"`` draws them in a band around the measured depth
   where ``depth_hint > 0`` (hierarchical elsewhere); for
   ``sampling="stratified"`` all ``n_coarse + n_fine`` samples are stratified;
3. evaluates the network at the fine samples (one more batched call; coarse
   outputs are reused, so every sample is evaluated exactly once);
4. sorts the merged depths, computes the paper's Eq. 1 weights on the sorted
   samples, and maps the weights back to the evaluation order, so per-sample
   features are blended where they were computed (no gather/copy of the
   ``(N, S, F)`` feature tensors, which matters for naive rendering at k = 1536);
5. blends depth, depth variance, latent features, semantic logits and colour
   with batched matrix products ``(N, 1, S) @ (N, S, F)``;
6. decodes features (:meth:`VolumeRenderer.decode`: ``G`` for latent rendering,
   identity for naive rendering).

:meth:`VolumeRenderer.render_band` is the cheap readout of a ray whose depth is
measured: a few samples in a narrow band around that depth only (see
:mod:`ffframework.renderers.readout`).

Sample placement is jittered in ``train()`` mode and deterministic in ``eval()`` mode.
"""

from __future__ import annotations

import abc
from typing import Any

import torch
from torch import Tensor

from ffframework.interfaces import (
    FieldOutput,
    Intrinsics,
    Rays,
    Renderer,
    RenderOutput,
    SceneNetwork,
)
from ffframework.renderers.compositing import interval_lengths, render_weights
from ffframework.renderers.readout import render_frame
from ffframework.renderers.sampling import depth_band_samples, sample_pdf, stratified_samples
from ffframework.renderers.specs import RendererConfig, SamplingMode


def _blend(w: Tensor, values: Tensor) -> Tensor:
    """``sum_i w_i v_i``: ``(N, S)`` weights and ``(N, S, F)`` values to ``(N, F)`` via bmm."""
    return torch.bmm(w.unsqueeze(1).to(values.dtype), values).squeeze(1)


def _as_bound(value: float | Tensor, n: int, like: Tensor, name: str) -> Tensor:
    if isinstance(value, Tensor):
        b = value.to(device=like.device, dtype=like.dtype)
        if b.ndim == 0:
            b = b.expand(n)
        if tuple(b.shape) != (n,):
            raise ValueError(
                f"renderer: {name} must be a float or an ({n},) tensor, got {tuple(b.shape)}"
            )
        return b
    return torch.full((n,), float(value), device=like.device, dtype=like.dtype)


#: The renderer settings' defaults, stated once (the options' config dataclass).
_DEFAULTS = RendererConfig()


class VolumeRenderer(Renderer, abc.ABC):
    """Shared implementation of the latent and naive renderers.

    Args:
        feature_dim: ``k``, decoded feature size per ray (0 = geometry only).
        latent_dim: ``h``, size of the rendered latent (used by latent rendering).
        n_coarse: Stratified samples per ray (iMAP: 32).
        n_fine: Extra samples per ray (iMAP: 12 importance samples).
        sampling: A :class:`ffframework.renderers.specs.SamplingMode` (or its name).
        depth_band: Half-width (metres) of the depth-guided band around the measured depth.
        seed: Seed of any parameter initialisation.

    The last interval of every ray is open (``delta = 1e10``, NeRF / iMAP).
    """

    def __init__(
        self,
        feature_dim: int,
        latent_dim: int,
        n_coarse: int = _DEFAULTS.n_coarse,
        n_fine: int = _DEFAULTS.n_fine,
        sampling: SamplingMode | str = _DEFAULTS.sampling,
        depth_band: float = _DEFAULTS.depth_band,
        seed: int | None = _DEFAULTS.seed,
    ) -> None:
        super().__init__()
        name = type(self).__name__
        if feature_dim < 0 or latent_dim < 0:
            raise ValueError(
                f"{name}: feature_dim and latent_dim must be >= 0, got {feature_dim}, {latent_dim}"
            )
        if n_coarse < 1 or n_fine < 0:
            raise ValueError(
                f"{name}: need n_coarse >= 1 and n_fine >= 0, got {n_coarse}, {n_fine}"
            )
        if sampling not in tuple(SamplingMode):
            raise ValueError(
                f"{name}: unknown sampling {sampling!r}; "
                f"choose from {[m.value for m in SamplingMode]}"
            )
        if not depth_band > 0:
            raise ValueError(f"{name}: depth_band must be positive, got {depth_band}")
        self.feature_dim = int(feature_dim)
        self.latent_dim = int(latent_dim)
        self.n_coarse = int(n_coarse)
        self.n_fine = int(n_fine)
        self.sampling = SamplingMode(sampling)
        self.depth_band = float(depth_band)
        self.seed = seed

    @property
    def n_samples(self) -> int:
        """Samples per ray ``S = n_coarse + n_fine``."""
        return self.n_coarse + self.n_fine

    # ------------------------------------------------------------------ hooks

    @abc.abstractmethod
    def decode(self, latent: Tensor) -> Tensor:
        """Rendered per-ray feature ``(N, F)`` to the decoded ``(N, k)`` feature."""

    # ------------------------------------------------------------------ pipeline

    def _query(self, scene: SceneNetwork, t: Tensor, rays: Rays, with_latent: bool) -> FieldOutput:
        pts = (
            rays.origins[:, None, :]
            + t[..., None].to(rays.directions.dtype) * rays.directions[:, None, :]
        )
        p0 = next(iter(scene.parameters()), None)
        if p0 is not None and p0.is_floating_point() and pts.dtype != p0.dtype:
            pts = pts.to(p0.dtype)  # e.g. float64 poses with a float32 network
        if not with_latent and getattr(scene, "accepts_with_latent", False):
            return scene(pts, with_latent=False)
        out = scene(pts)
        if not with_latent:
            out = FieldOutput(out.density, None, out.semantics, out.colour)
        return out

    def forward(  # noqa: D417 - documented below
        self,
        scene: SceneNetwork,
        rays: Rays,
        near: float | Tensor,
        far: float | Tensor,
        depth_hint: Tensor | None = None,
        *,
        features: bool = True,
        generator: torch.Generator | None = None,
        decode: bool = True,
    ) -> RenderOutput:
        """Render ``rays`` through ``scene``.

        Args:
            scene: The scene network (its ``latent_dim`` should be ``scene_feature_dim``).
            rays: ``N`` world rays (z-normalised directions).
            near: Near bound (metres of depth), float or ``(N,)``.
            far: Far bound, float or ``(N,)``; must exceed ``near``.
            depth_hint: Optional ``(N,)`` measured depth (0 = unknown) for depth-guided sampling.
            features: False skips the latent/feature head and decoding (fast tracking).
            generator: Optional RNG for the sample jitter in train mode.
            decode: False renders the latent but leaves ``feature`` None (no ``G``), for
                readouts that classify in latent space.

        Returns:
            :class:`RenderOutput` with ``weights``/``z_vals`` ``(N, S)`` in depth order.
        """
        near_t, far_t, tdtype = self._check_rays(rays, near, far, depth_hint)
        d = rays.directions
        rand = self.training
        ray_norm = d.detach().norm(dim=-1).to(tdtype)

        n_first = (
            self.n_samples
            if self.sampling == SamplingMode.stratified or self.n_fine == 0
            else self.n_coarse
        )
        with torch.no_grad():
            t_c, _ = stratified_samples(near_t, far_t, n_first, randomise=rand, generator=generator)
        out_c = self._query(scene, t_c, rays, features)
        parts_t, parts_out = [t_c], [out_c]

        if n_first < self.n_samples:
            with torch.no_grad():
                delta_c = interval_lengths(t_c, far_t, ray_norm)
                w_c = render_weights(out_c.density.detach().to(tdtype), delta_c)
                # Sample i's weight is spread over the interval *before* it, [t_{i-1}, t_i]
                # (t_{-1} = near): when the density jumps between two samples the surface
                # lies in that interval, where the fine samples then land. (NeRF uses
                # mid-point bins, which cover only half of it.)
                bins = torch.cat([near_t[:, None], t_c], dim=-1)
                t_f = sample_pdf(bins, w_c, self.n_fine, randomise=rand, generator=generator)
                if self.sampling == SamplingMode.depth_guided and depth_hint is not None:
                    hint = depth_hint.to(device=t_f.device, dtype=tdtype)
                    has = hint > 0
                    t_g = depth_band_samples(
                        hint,
                        near_t,
                        far_t,
                        self.n_fine,
                        self.depth_band,
                        randomise=rand,
                        generator=generator,
                    )
                    t_f = torch.where(has[:, None], t_g, t_f)
            parts_t.append(t_f)
            parts_out.append(self._query(scene, t_f, rays, features))

        return self._composite(parts_t, parts_out, far_t, ray_norm, features, decode)

    def _check_rays(
        self, rays: Rays, near: float | Tensor, far: float | Tensor, depth_hint: Tensor | None
    ) -> tuple[Tensor, Tensor, torch.dtype]:
        """Validate a render call; ``(near (N,), far (N,), dtype of t)``."""
        n = len(rays)
        o, d = rays.origins, rays.directions
        if n == 0:
            raise ValueError(f"{type(self).__name__}: no rays to render")
        if not (torch.isfinite(o).all() and torch.isfinite(d).all()):
            raise ValueError(f"{type(self).__name__}: ray origins/directions contain NaN or inf")
        tdtype = d.dtype if d.is_floating_point() else torch.float32
        near_t = _as_bound(near, n, d.detach().to(tdtype), "near")
        far_t = _as_bound(far, n, d.detach().to(tdtype), "far")
        if not bool((far_t > near_t).all()):
            raise ValueError(f"{type(self).__name__}: far must exceed near for every ray")
        if depth_hint is not None and tuple(depth_hint.shape) != (n,):
            raise ValueError(
                f"{type(self).__name__}: depth_hint must have shape ({n},), "
                f"got {tuple(depth_hint.shape)}"
            )
        return near_t, far_t, tdtype

    def render_band(
        self,
        scene: SceneNetwork,
        rays: Rays,
        near: float | Tensor,
        far: float | Tensor,
        depth: Tensor,
        n_samples: int = 2,
        band: float | None = None,
        *,
        features: bool = True,
        decode: bool = True,
    ) -> RenderOutput:
        """Cheap render of rays whose depth is measured: ``n_samples`` in a band around it.

        The measured depth already says where the surface is, so the coarse pass that
        searches for it is skipped; the samples are the deterministic stratified ones of
        ``[depth - band, depth + band]`` (clipped to ``[near, far]``) and the Eq. 1 weights
        are computed on them alone. A ray whose band is empty (every density zero) takes
        the plain mean of its samples' outputs, i.e. the field at the measured surface.
        No gradients are needed (readout), but none are blocked either.

        Args:
            scene: The scene network.
            rays: ``N`` world rays (z-normalised directions).
            near: Near bound, float or ``(N,)``.
            far: Far bound, float or ``(N,)``.
            depth: ``(N,)`` measured depth, every entry ``> 0``.
            n_samples: Samples per ray (>= 1).
            band: Half-width of the band, metres (None: this renderer's ``depth_band``).
            features: Render the latent (and decode it unless ``decode`` is False).
            decode: Decode the latent with :meth:`decode`.

        Returns:
            :class:`RenderOutput` with ``weights`` / ``z_vals`` ``(N, n_samples)``.
        """
        near_t, far_t, tdtype = self._check_rays(rays, near, far, depth)
        if n_samples < 1:
            raise ValueError(f"{type(self).__name__}: n_samples must be >= 1, got {n_samples}")
        half = self.depth_band if band is None else float(band)
        if not half > 0:
            raise ValueError(f"{type(self).__name__}: band must be positive, got {band}")
        hint = depth.to(device=near_t.device, dtype=tdtype)
        if not bool((hint > 0).all()):
            raise ValueError(f"{type(self).__name__}: render_band needs depth > 0 on every ray")
        with torch.no_grad():
            t = depth_band_samples(hint, near_t, far_t, n_samples, half, randomise=False)
        out = self._query(scene, t, rays, features)
        ray_norm = rays.directions.detach().norm(dim=-1).to(tdtype)
        return self._composite([t], [out], far_t, ray_norm, features, decode, empty_mean=True)

    def _composite(
        self,
        parts_t: list[Tensor],
        parts_out: list[FieldOutput],
        far: Tensor,
        ray_norm: Tensor,
        features: bool,
        decode: bool = True,
        empty_mean: bool = False,
    ) -> RenderOutput:
        sizes = [t.shape[1] for t in parts_t]
        t_all = torch.cat(parts_t, dim=-1)
        rho_all = torch.cat([p.density for p in parts_out], dim=-1)
        if len(parts_t) > 1:
            t_sorted, order = t_all.sort(dim=-1)
            rho_sorted = rho_all.gather(-1, order)
        else:
            t_sorted, order, rho_sorted = t_all, None, rho_all
        delta = interval_lengths(t_sorted, far, ray_norm)
        w_sorted = render_weights(rho_sorted, delta.to(rho_sorted.dtype))
        t_w = t_sorted.to(w_sorted.dtype)
        depth = (w_sorted * t_w).sum(-1)
        depth_var = (w_sorted * (t_w - depth[:, None]) ** 2).sum(-1)
        acc = w_sorted.sum(-1)
        # weights back in evaluation order, split per network call
        w_eval = w_sorted if order is None else w_sorted.gather(-1, order.argsort(dim=-1))
        if empty_mean:
            # band readout: a ray that saw no density is read at its samples (the measured
            # surface) instead of blending nothing; depth / acc stay the Eq. 1 values
            empty = (acc <= 0)[:, None]
            w_eval = torch.where(empty, torch.full_like(w_eval, 1.0 / w_eval.shape[1]), w_eval)
        w_parts = list(w_eval.split(sizes, dim=-1))

        def blend(attr: str) -> Tensor | None:
            vals = [getattr(p, attr) for p in parts_out]
            if any(v is None for v in vals):
                return None
            total = _blend(w_parts[0], vals[0])
            for w, v in zip(w_parts[1:], vals[1:], strict=True):
                total = total + _blend(w, v)
            return total

        latent = blend("latent") if features else None
        feature = (
            self.decode(latent)
            if (decode and features and latent is not None and self.feature_dim)
            else None
        )
        return RenderOutput(
            depth=depth,
            depth_var=depth_var,
            weights=w_sorted,
            z_vals=t_sorted,
            latent=latent,
            feature=feature,
            semantics=blend("semantics"),
            colour=blend("colour"),
            acc=acc,
        )

    # ------------------------------------------------------------------ helpers

    def render_image(
        self,
        scene: SceneNetwork,
        intrinsics: Intrinsics,
        pose: Tensor,
        near: float,
        far: float,
        chunk: int = 4096,
        **kwargs: Any,
    ) -> dict[str, Tensor]:
        """Full-frame render with this renderer (:func:`ffframework.renderers.image.render_image`).

        Args:
            scene: The scene network.
            intrinsics: Camera intrinsics of the full-resolution image.
            pose: ``(4, 4)`` camera-to-world pose.
            near: Near bound, metres.
            far: Far bound, metres.
            chunk: Rays per renderer call.
            **kwargs: ``size``, ``depth``, ``features`` of
                :func:`ffframework.renderers.readout.render_frame`.

        Returns:
            ``depth``, ``depth_var``, ``acc`` ``(H, W)`` and the feature maps ``(H, W, ...)``.
        """
        # readout.render_frame, not image.render_image: image imports latent, which imports
        # this module, and the renderer is known here (no default to build)
        return render_frame(self, scene, intrinsics, pose, near, far, chunk, **kwargs)

    def extra_repr(self) -> str:  # noqa: D102 - nn.Module hook
        return (
            f"feature_dim={self.feature_dim}, scene_feature_dim={self.scene_feature_dim}, "
            f"samples={self.n_coarse}+{self.n_fine}, sampling={self.sampling.value}"
        )
