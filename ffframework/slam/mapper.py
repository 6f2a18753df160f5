"""The mapper: joint optimisation of the map and the keyframe poses.

Follows iMAP (Sec. 3.2-3.4) and the paper (Sec. III-A).

One mapping *step* optimises, with Adam, the scene network, the renderer's own
parameters (the latent decoder ``G`` of latent rendering, paper Eq. 2) and the
se(3) increments of the window's keyframe poses (the first keyframe is fixed) on

* the geometric loss (``renderers.losses.geometric_loss``) of pixels drawn at full
  resolution by image active sampling (:mod:`ffframework.slam.active_sampling`),
* the feature L2 loss (``renderers.losses.feature_loss``) at sparse feature-map cell
  centres (``frontends.sampling.feature_cell_centres``, border cells skipped), also
  where the sensor has no depth: those rays get no depth hint, so the renderer places
  its samples by the field's own density (hierarchical sampling),
* the semantic cross-entropy at clicked pixels, cast from their keyframe with its
  optimised pose (``renderers.losses.semantic_loss``),
* the photometric L1 loss when the scene has a colour head (iLabel-style baselines),

over a window of the current frame plus keyframes chosen by the keyframe policy
(iMAP's loss-guided keyframe sampling). A *round* is ``iterations`` steps, the unit
``mapping_hz`` counts. A step whose loss or gradients are not finite is skipped
(nothing is written); parameters that become non-finite after a step are restored
from the last good copy, so a bad frame never corrupts the map.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from ffframework import geometry
from ffframework.slam import active_sampling as active
from ffframework.slam.mapper_config import MapperConfig  # re-exported: torch-free home
from ffframework.slam.state import Keyframe, SlamState

__all__ = ["MapperConfig", "Mapper", "LossHook"]

#: ``hook(mapper, window) -> {name: scalar loss}``: extra loss terms (e.g. label heads).
LossHook = Callable[["Mapper", list[Keyframe]], dict[str, Tensor]]


class Mapper:
    """Optimises the map of a :class:`SlamState` (see module doc).

    Args:
        state: The SLAM state (its scene and renderer are optimised in place).
        keyframe_policy: Chooses the window's keyframes (``select``).
        config: Mapping settings.
        ignore_border: ``(rows, cols)`` of feature cells to skip at each border
            (the front-end's ``ignore_border``).
    """

    def __init__(
        self,
        state: SlamState,
        keyframe_policy: Any,
        config: MapperConfig | None = None,
        ignore_border: tuple[int, int] = (0, 0),
    ) -> None:
        self.state = state
        self.policy = keyframe_policy
        self.cfg = config or MapperConfig()
        self.ignore_border = (int(ignore_border[0]), int(ignore_border[1]))
        self.loss_hooks: list[LossHook] = []
        self.optimizer: torch.optim.Optimizer | None = None
        self._net_params: list[Tensor] = []
        self._pose_params: dict[int, Tensor] = {}
        self._backup: list[Tensor] | None = None
        self._steps = 0
        self._cell_cache: dict[tuple, tuple[Tensor, Tensor]] = {}
        self.last_stats: dict[str, float] = {}

    # ------------------------------------------------------------------ optimiser

    def _network_groups(self) -> list[dict[str, Any]]:
        """Parameter groups of the map, at the mapper's ``lr`` unless the scene says otherwise.

        The scene's own (:meth:`ffframework.interfaces.SceneNetwork.param_groups`), then the
        renderer's (``G`` of latent rendering).
        """
        st = self.state
        groups = [dict(g) for g in st.scene.param_groups(self.cfg.lr)]
        renderer = [p for p in st.renderer.parameters() if p.requires_grad]
        groups.append({"params": renderer, "lr": self.cfg.lr, "name": "renderer"})
        for g in groups:
            g["params"] = list(g["params"])
        return groups

    def _sync_optimizer(self) -> None:
        """(Re)build Adam when the network's parameters changed; follow keyframe changes."""
        groups = self._network_groups()
        net = [p for g in groups for p in g["params"]]
        kfs = {kf.id: kf.delta for kf in self.state.keyframe_list() if not kf.fixed}
        if self.cfg.pose_lr == 0:
            kfs = {}
        same_net = len(net) == len(self._net_params) and all(
            a is b for a, b in zip(net, self._net_params, strict=True)
        )
        if self.optimizer is None or not same_net:
            old_state = self.optimizer.state if self.optimizer is not None else {}
            groups.append({"params": list(kfs.values()), "lr": self.cfg.pose_lr, "name": "poses"})
            self.optimizer = torch.optim.Adam(groups)
            for p in net + list(kfs.values()):
                if p in old_state:
                    self.optimizer.state[p] = old_state[p]
            self._net_params, self._pose_params = net, dict(kfs)
            self._backup = None
            return
        if kfs.keys() != self._pose_params.keys():
            group = self.optimizer.param_groups[-1]  # the poses' group comes last
            group["params"] = list(kfs.values())
            for kf_id, p in self._pose_params.items():
                if kf_id not in kfs:
                    self.optimizer.state.pop(p, None)
            self._pose_params = dict(kfs)

    def _sync_classes(self) -> None:
        """Grow the semantic head until it has a logit per named class."""
        scene = self.state.scene
        n = len(self.state.class_names)
        if getattr(scene, "num_classes", 0) >= n:
            return
        with self.state.map_lock:
            while scene.num_classes < n:
                scene.add_class()
            scene.to(self.state.device)
            self.state.map_version += 1

    # ------------------------------------------------------------------ sampling

    def _index(self, kf: Keyframe) -> active.SamplingIndex:
        grid = (int(self.cfg.grid[0]), int(self.cfg.grid[1]))
        idx = kf._sampling_index
        if idx is None or idx.grid != grid:
            idx = active.build_index(kf.depth > 0, grid)
            kf._sampling_index = idx
        return idx

    def _cells(
        self, feature_hw: tuple[int, int], image_hw: tuple[int, int]
    ) -> tuple[Tensor, Tensor]:
        """Flat indices and pixel centres of the supervised feature cells."""
        key = (feature_hw, image_hw, self.ignore_border)
        if key not in self._cell_cache:
            from ffframework.frontends.sampling import feature_cell_centres, valid_cell_mask

            centres = feature_cell_centres(feature_hw, image_hw).to(
                self.state.device, torch.float32
            )
            mask = valid_cell_mask(feature_hw, self.ignore_border).reshape(-1).to(self.state.device)
            flat = torch.nonzero(mask, as_tuple=False).squeeze(1)
            if flat.numel() == 0:
                raise ValueError(
                    f"mapper: ignore_border {self.ignore_border} leaves no feature cell of a "
                    f"{feature_hw[0]}x{feature_hw[1]} feature map"
                )
            self._cell_cache[key] = (flat, centres[flat])
        return self._cell_cache[key]

    def _feature_targets(self, kf: Keyframe, gen: torch.Generator) -> tuple[Tensor, Tensor]:
        """Pixels ``(n, 2)`` and targets ``(n, k)`` of one frame's sparse feature supervision.

        Random valid cell centres with their own features (paper Sec. III-A: supervision at
        feature-map resolution).
        """
        assert kf.features is not None
        k, fh, fw = kf.features.shape
        h, w = kf.hw
        flat, centres = self._cells((fh, fw), (h, w))
        n = min(self.cfg.feature_rays_per_frame, flat.numel())
        dev = self.state.device
        pick = torch.randint(flat.numel(), (n,), generator=gen, device=dev)
        return centres[pick], kf.features.reshape(k, -1)[:, flat[pick]].T.float()

    # ------------------------------------------------------------------ one step

    def _render(
        self, uv: Tensor, intr: Tensor, poses: Tensor, hint: Tensor | None, features: bool, gen
    ):
        rays = geometry.generate_rays(uv, intr, poses)
        return self.state.renderer(
            self.state.scene,
            rays,
            self.state.near,
            self.state.far,
            depth_hint=hint,
            features=features,
            generator=gen,
        )

    def step(self, window: list[Keyframe]) -> dict[str, float]:
        """One optimisation step on ``window``; returns the loss terms (floats).

        A non-finite loss or gradient skips the step (``{"skipped": 1.0, ...}``) and is
        recorded as an event; parameters are never written then.
        """
        st = self.state
        if not window:
            raise ValueError("mapper: empty window")
        self._sync_classes()
        self._sync_optimizer()
        gen = st.generator("mapper")
        st.scene.train()
        st.renderer.train()
        poses = torch.stack([kf.pose_differentiable() for kf in window])  # (W, 4, 4)
        intr = torch.stack([kf.intrinsics.to_tensor(st.device) for kf in window])  # (W, 4)

        terms, depth_rays = self._depth_terms(window, poses, intr, gen)
        terms.update(self._feature_terms(window, poses, intr, gen))
        terms.update(self._semantic_terms(gen))
        for hook in self.loss_hooks:
            terms.update(hook(self, window))
        if not terms:
            return {"loss": math.nan, "skipped": 0.0}
        stats = self._apply(window, terms)
        if stats["skipped"]:
            return stats
        if depth_rays is not None:
            self._update_statistics(window, *depth_rays)
        self.last_stats = stats
        return stats

    # ------------------------------------------------------------------ the ray batches

    def _depth_batch(
        self, window: list[Keyframe], gen: torch.Generator
    ) -> tuple[Tensor, Tensor, Tensor, Tensor] | None:
        """Depth rays of the window: full resolution, image active sampling over valid pixels.

        Returns:
            ``(uv (n, 2), depth (n,), frame (n,), region (n,))``, or None when no frame of
            the window has a valid depth pixel.
        """
        uv_l, d_l, fid_l, reg_l = [], [], [], []
        for j, kf in enumerate(window):
            idx = self._index(kf)
            if idx.num_valid == 0:
                continue
            probs = active.region_probabilities(idx, kf.region_loss, self.cfg.uniform_fraction)
            rows, cols, reg = active.sample_pixels(idx, self.cfg.rays_per_frame, probs, gen)
            uv_l.append(torch.stack([cols.float() + 0.5, rows.float() + 0.5], -1))
            d_l.append(kf.depth[rows, cols])
            fid_l.append(torch.full_like(rows, j))
            reg_l.append(reg)
        if not uv_l:
            return None
        return torch.cat(uv_l), torch.cat(d_l), torch.cat(fid_l), torch.cat(reg_l)

    def _depth_terms(
        self, window: list[Keyframe], poses: Tensor, intr: Tensor, gen: torch.Generator
    ) -> tuple[dict[str, Tensor], tuple[Tensor, Tensor, Tensor] | None]:
        """The geometric (and photometric) loss of the depth rays.

        Returns:
            The loss terms, and ``(frame, region, normalised error)`` per ray for the
            keyframe statistics (None without depth rays).
        """
        from ffframework.renderers import losses

        cfg = self.cfg
        batch = self._depth_batch(window, gen)
        if batch is None:
            return {}, None
        uv, d, fid, reg = batch
        out = self._render(uv, intr[fid], poses[fid], d, False, gen)
        terms = {"depth": cfg.depth_weight * losses.geometric_loss(out, d)}
        with torch.no_grad():
            per_ray = (out.depth - d).abs() / out.depth_var.clamp_min(1e-4).sqrt()
        if cfg.colour_weight > 0 and out.colour is not None:
            rgb = torch.cat(
                [kf.rgb[r, c].float() / 255 for kf, r, c in _split_rows(window, uv, fid)]
            )
            terms["colour"] = cfg.colour_weight * losses.photometric_loss(out.colour, rgb)
        return terms, (fid, reg, per_ray)

    def _feature_batch(
        self, window: list[Keyframe], gen: torch.Generator
    ) -> tuple[Tensor, Tensor, Tensor, Tensor] | None:
        """Feature rays: sparse cell centres, also where depth is invalid (no hint there).

        Returns:
            ``(uv (n, 2), target (n, k), depth hint (n,), frame (n,))``, or None when no
            window frame has features.
        """
        uv_l, t_l, hint_l, fid_l = [], [], [], []
        for j, kf in enumerate(window):
            if kf.features is None:
                continue
            h, w = kf.hw
            uvc, target = self._feature_targets(kf, gen)
            r = geometry.pixel_index(uvc[:, 1], h)
            c = geometry.pixel_index(uvc[:, 0], w)
            uv_l.append(uvc)
            t_l.append(target)
            hint_l.append(kf.depth[r, c])
            fid_l.append(torch.full((uvc.shape[0],), j, device=self.state.device, dtype=torch.long))
        if not uv_l:
            return None
        return torch.cat(uv_l), torch.cat(t_l), torch.cat(hint_l), torch.cat(fid_l)

    def _feature_terms(
        self, window: list[Keyframe], poses: Tensor, intr: Tensor, gen: torch.Generator
    ) -> dict[str, Tensor]:
        """The L2 feature loss (paper Sec. III-A) at the window's feature rays."""
        from ffframework.renderers import losses

        cfg, renderer = self.cfg, self.state.renderer
        if cfg.feature_weight <= 0 or cfg.feature_rays_per_frame <= 0 or renderer.feature_dim <= 0:
            return {}
        batch = self._feature_batch(window, gen)
        if batch is None:
            return {}
        uv, target, hint, fid = batch
        if target.shape[1] != renderer.feature_dim:
            raise ValueError(
                f"mapper: keyframe features have {target.shape[1]} channels but the renderer "
                f"decodes {renderer.feature_dim}"
            )
        out = self._render(uv, intr[fid], poses[fid], hint, True, gen)
        return {"feature": cfg.feature_weight * losses.feature_loss(out.feature, target)}

    def _semantic_terms(self, gen: torch.Generator) -> dict[str, Tensor]:
        """Cross-entropy at the clicked pixels of keyframes, cast with their optimised poses."""
        from ffframework.renderers import losses

        st = self.state
        if self.cfg.semantic_weight <= 0 or st.scene.num_classes <= 0:
            return {}
        clicks = st.active_clicks()
        if not clicks:
            return {}
        dev = st.device
        uv = torch.tensor([[c.u, c.v] for c, _ in clicks], device=dev, dtype=torch.float32)
        labels = torch.tensor([c.class_id for c, _ in clicks], device=dev, dtype=torch.long)
        poses = torch.stack([kf.pose_differentiable() for _, kf in clicks])
        intr = torch.stack([kf.intrinsics.to_tensor(dev) for _, kf in clicks])
        hint = torch.stack(
            [
                kf.depth[geometry.pixel_index(c.v, kf.hw[0]), geometry.pixel_index(c.u, kf.hw[1])]
                for c, kf in clicks
            ]
        )
        out = self._render(uv, intr, poses, hint, False, gen)
        if out.semantics is None:
            return {}
        return {"semantic": self.cfg.semantic_weight * losses.semantic_loss(out.semantics, labels)}

    # ------------------------------------------------------------------ the update

    def _apply(self, window: list[Keyframe], terms: dict[str, Tensor]) -> dict[str, float]:
        """Backpropagate the summed ``terms`` and take the Adam step, unless not finite.

        Returns:
            The loss terms as floats, ``loss`` and ``skipped`` (1.0 when nothing was written).
        """
        st = self.state
        assert self.optimizer is not None
        loss = sum(terms.values())
        stats = {name: float(v.detach()) for name, v in terms.items()}
        stats["loss"] = float(loss.detach())
        if not math.isfinite(stats["loss"]):
            return self._skip(window, f"non-finite mapping loss {stats}", stats)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grads = [p.grad for g in self.optimizer.param_groups for p in g["params"]]
        if not _all_finite([g for g in grads if g is not None]):
            self.optimizer.zero_grad(set_to_none=True)
            return self._skip(window, "non-finite mapping gradient", stats)
        with st.map_lock:
            if self._steps % max(self.cfg.backup_every, 1) == 0 or self._backup is None:
                self._save_backup()
            self.optimizer.step()
            if not _all_finite(self._net_params):
                self._restore()
                st.map_version += 1
                return self._skip(
                    window, "parameters became non-finite; restored the last good copy", stats
                )
            st.map_version += 1
        self._steps += 1
        st.count("mapping_steps")
        stats["skipped"] = 0.0
        return stats

    def _save_backup(self) -> None:
        """Copy the network's parameters into the backup (allocated once, then refilled)."""
        params = [p.detach() for p in self._net_params]
        if self._backup is None or len(self._backup) != len(params):
            self._backup = [torch.empty_like(p) for p in params]
        with torch.no_grad():
            for b, p in zip(self._backup, params, strict=True):
                b.copy_(p)

    def _update_statistics(
        self, window: list[Keyframe], fid: Tensor, reg: Tensor, per_ray: Tensor
    ) -> None:
        g = int(self.cfg.grid[0]) * int(self.cfg.grid[1])
        for j, kf in enumerate(window):
            sel = fid == j
            if not bool(sel.any()):
                continue
            vals = per_ray[sel]
            kf.region_loss = active.update_region_loss(kf.region_loss, reg[sel], vals, g)
            finite = vals[torch.isfinite(vals)]
            if finite.numel():
                kf.loss = float(finite.mean())

    def _restore(self) -> None:
        assert self._backup is not None and self.optimizer is not None
        with torch.no_grad():
            for p, b in zip(self._net_params, self._backup, strict=True):
                p.copy_(b)
            for p in self._pose_params.values():
                if not bool(torch.isfinite(p).all()):
                    p.zero_()
        self.optimizer.state.clear()  # the moments may be corrupted too

    def _skip(self, window: list[Keyframe], why: str, stats: dict[str, float]) -> dict[str, float]:
        frames = [kf.frame_index for kf in window]
        self.state.record_event(
            "mapping_step_skipped", frames[0] if frames else None, message=why, window=frames
        )
        self.state.count("mapping_steps_skipped")
        stats = dict(stats)
        stats["skipped"] = 1.0
        self.last_stats = stats
        return stats

    # ------------------------------------------------------------------ rounds

    def window(self, current: Keyframe | None) -> list[Keyframe]:
        """The next window: keyframes chosen by the policy plus ``current`` (when it is not one)."""
        n = self.cfg.window - (1 if current is not None else 0)
        ids = self.policy.select(self.state, n) if n > 0 else []
        kfs = self.state.keyframes
        win = [kfs[i] for i in ids if i in kfs]
        if current is not None and all(k is not current for k in win):
            win.append(current)
        return win

    def run(self, current: Keyframe | None, iterations: int | None = None) -> dict[str, float]:
        """A mapping round: ``iterations`` steps, the window re-chosen before each.

        Returns:
            Mean of each loss term over the steps that ran, ``steps`` and ``skipped``.
        """
        n = self.cfg.iterations if iterations is None else int(iterations)
        out = self._run_steps(n, lambda: self.window(current))
        if n > 0:
            self.state.count("mapping_rounds")
        return out

    def uniform_window(self) -> list[Keyframe]:
        """``window`` keyframes drawn uniformly, without replacement, from all of them."""
        kfs = self.state.keyframe_list()
        m = min(self.cfg.window, len(kfs))
        if m == 0:
            return []
        gen = self.state.generator("final_pass", "cpu")
        return [kfs[int(i)] for i in torch.randperm(len(kfs), generator=gen)[:m]]

    def final_steps(self) -> int:
        """Steps of the final pass: ``final_iterations`` + ``final_share`` x the online steps."""
        online = self.state.counters.get("mapping_rounds", 0) * self.cfg.iterations
        return int(self.cfg.final_iterations) + round(float(self.cfg.final_share) * online)

    def final_pass(self, iterations: int | None = None) -> dict[str, float]:
        """:meth:`final_steps` steps on uniform keyframe windows, once the sequence has ended.

        Every keyframe then weighs the same in the map that is read out, where the online
        windows favour the newest views (:meth:`window`).

        Returns:
            Mean of each loss term over the steps that ran, ``steps`` and ``skipped``.
        """
        n = self.final_steps() if iterations is None else int(iterations)
        out = self._run_steps(n, self.uniform_window)
        self.state.count("final_steps", int(out["steps"]))
        return out

    def _run_steps(self, n: int, next_window: Callable[[], list[Keyframe]]) -> dict[str, float]:
        """Up to ``n`` steps, each on ``next_window()``; the mean of each loss term over them."""
        acc: dict[str, float] = {}
        done = skipped = 0
        for _ in range(n):
            win = next_window()
            if not win:
                break
            s = self.step(win)
            if s.get("skipped", 0.0):
                skipped += 1
                continue
            done += 1
            for k, v in s.items():
                if k != "skipped" and math.isfinite(v):
                    acc[k] = acc.get(k, 0.0) + v
        out = {k: v / max(done, 1) for k, v in acc.items()}
        out.update(steps=float(done), skipped=float(skipped))
        return out

    def bootstrap(self, iterations: int | None = None) -> dict[str, float]:
        """Optimise on the first keyframe alone (before the first frame is tracked)."""
        kfs = self.state.keyframe_list()
        if not kfs:
            raise RuntimeError("mapper: bootstrap needs the first keyframe")
        n = self.cfg.bootstrap_iterations if iterations is None else int(iterations)
        return self._run_steps(n, lambda: [kfs[0]])


def _split_rows(window: list[Keyframe], uv: Tensor, fid: Tensor):
    """Per window frame: ``(keyframe, rows, cols)`` of the rays in ``uv`` that belong to it.

    Rays are grouped by frame, so the concatenation follows the order of ``uv``.
    """
    rows = geometry.pixel_index(uv[:, 1])
    cols = geometry.pixel_index(uv[:, 0])
    for j, kf in enumerate(window):
        sel = fid == j
        if bool(sel.any()):
            yield kf, rows[sel], cols[sel]


def _all_finite(tensors: list[Tensor]) -> bool:
    """True when no tensor holds a NaN or inf (one device sync for all of them).

    A tensor's sum is non-finite when any entry is (NaN and inf propagate; only a sum of
    finite values beyond the float range overflows, which is treated as non-finite too).
    """
    if not tensors:
        return True
    return bool(torch.isfinite(torch.stack([t.detach().sum() for t in tensors])).all())
