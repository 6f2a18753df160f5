"""``voxel_fusion``: explicit 3D fusion of 2D front-end features, the ConceptFusion way.

The baseline the neural map must clear: a TSDF voxel grid (Open3D's
``VoxelBlockGrid``, ``voxel`` <= 2 cm) integrated from the RGB-D frames at the run's
poses, each voxel near the surface holding the running mean of the front-end
feature its centre projects to (bilinear in the feature map, the convention of
:mod:`ffframework.frontends.sampling`) over the frames that saw it. A view is read
out by ray casting the TSDF: each pixel's feature is the trilinear mix of the
surface voxels around its hit, classified by the nearest-click cosine rule of
:class:`~ffframework.labels.baselines.FeatureKNN2D`, with each click's anchor read
from the fused grid at the click (the fused map's ``rendered`` anchors). Pixels
whose ray misses the surface get the front-end's own 2D label (as the fused
readout's ``holes=front_end``).

Feature storage: front-end features are wide (1280 channels for EfficientNet-Lite0)
and a voxel attribute of that width on every voxel of every allocated block would
take gigabytes, so the grid holds only ``tsdf`` and ``weight`` and the features live
in a side table (float16 rows, float32 counts) with a row for each voxel that was
ever within ``surface`` of a measured surface, indexed by the voxel's flattened
buffer index. The features are exact (no projection to fewer channels).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

from ffframework.datasets.clicks import Click
from ffframework.frontends.sampling import sample_features
from ffframework.interfaces import FrontEnd, Intrinsics, check_shape
from ffframework.open3d_bridge import cpu_voxel_block_grid, open3d_camera_matrix

__all__ = ["VoxelFeatureFusion"]

_BLOCK = 8  # voxels per block edge


class VoxelFeatureFusion:
    """A TSDF grid with fused front-end features, labelled by the nearest click.

    Args:
        frontend: A frozen front-end.
        intrinsics: The frames' camera (ffframework pixel-centre convention).
        voxel: Voxel edge in metres (<= 0.02 by default).
        trunc_voxels: TSDF truncation in voxels.
        surface: A voxel's feature is fused while ``|sdf| < surface * voxel``.
        depth_max: Depths beyond this are not integrated (m).
        block_count: Initial capacity of the block hash map (it grows as needed).
        device: Where the front-end runs.

    Raises:
        ValueError: A non-positive voxel, truncation or surface band.
    """

    name = "voxel_fusion"

    def __init__(
        self,
        frontend: FrontEnd,
        intrinsics: Intrinsics,
        *,
        voxel: float = 0.02,
        trunc_voxels: float = 4.0,
        surface: float = 1.0,
        depth_max: float = 4.0,
        block_count: int = 20000,
        device: torch.device | str = "cpu",
    ) -> None:
        if not (voxel > 0 and trunc_voxels > 0 and surface > 0 and depth_max > 0):
            raise ValueError(
                "voxel_fusion: voxel, trunc_voxels, surface and depth_max must be positive, got "
                f"{voxel}, {trunc_voxels}, {surface}, {depth_max}"
            )
        self.frontend = frontend.to(device).eval()
        self.device = torch.device(device)
        self.intrinsics = intrinsics
        self.voxel, self.trunc_voxels = float(voxel), float(trunc_voxels)
        self.surface, self.depth_max = float(surface), float(depth_max)
        self.grid = cpu_voxel_block_grid({"tsdf": 1, "weight": 1}, self.voxel, block_count, _BLOCK)
        self.k = int(frontend.feature_dim)
        self._row_of: Tensor = torch.zeros(0, dtype=torch.long)  # buffer voxel -> row, -1 none
        self._feat = torch.zeros(0, self.k, dtype=torch.float16)
        self._count = torch.zeros(0, dtype=torch.float32)
        self._rows = 0
        self.frames = 0
        self.class_names: list[str] = []
        self.anchors = torch.zeros(0, self.k)
        self.anchor_classes = torch.zeros(0, dtype=torch.long)
        self._dots: Tensor | None = None  # (rows, M) table features . normalised anchors

    # ------------------------------------------------------------------ integration

    @torch.no_grad()
    def feature_map(self, rgb: Tensor) -> Tensor:
        """``(k, H', W')`` front-end map of an ``(H, W, 3)`` image in [0, 1]."""
        check_shape(rgb, ("H", "W", 3), "voxel_fusion: rgb")
        x = rgb.to(self.device, torch.float32).permute(2, 0, 1)[None]
        return self.frontend(x)[0].float().cpu()

    def _check_frame(self, rgb: Tensor, depth: Tensor, pose: Tensor | np.ndarray) -> np.ndarray:
        h, w = self.intrinsics.height, self.intrinsics.width
        check_shape(rgb, (h, w, 3), "voxel_fusion: rgb")
        check_shape(depth, (h, w), "voxel_fusion: depth")
        pose = np.asarray(pose, dtype=np.float64)
        if pose.shape != (4, 4) or not np.isfinite(pose).all():
            raise ValueError(f"voxel_fusion: pose must be a finite (4, 4) matrix, got {pose.shape}")
        if not torch.isfinite(depth).all():
            raise ValueError("voxel_fusion: depth has NaN or infinite values")
        return pose

    def _grow(self, capacity: int) -> None:
        if self._row_of.numel() < capacity:
            extra = torch.full((capacity - self._row_of.numel(),), -1, dtype=torch.long)
            self._row_of = torch.cat([self._row_of, extra])

    def _new_rows(self, n: int) -> Tensor:
        if self._rows + n > self._feat.shape[0]:
            size = max(2 * self._feat.shape[0], self._rows + n, 1024)
            feat = torch.zeros(size, self.k, dtype=torch.float16)
            count = torch.zeros(size, dtype=torch.float32)
            feat[: self._rows], count[: self._rows] = (
                self._feat[: self._rows],
                self._count[: self._rows],
            )
            self._feat, self._count = feat, count
        rows = torch.arange(self._rows, self._rows + n)
        self._rows += n
        return rows

    @torch.no_grad()
    def integrate(self, rgb: Tensor, depth: Tensor, pose: Tensor | np.ndarray) -> None:
        """Fuse one frame: TSDF update of the voxels in view, feature mean of those on the surface.

        Args:
            rgb: ``(H, W, 3)`` image in [0, 1].
            depth: ``(H, W)`` metres (0 = invalid).
            pose: ``(4, 4)`` camera-to-world.

        Raises:
            ValueError: Wrong shapes, a non-finite pose or depth.
        """
        import open3d as o3d
        import open3d.core as o3c

        pose = self._check_frame(rgb, depth, pose)
        intr = self.intrinsics
        d_np = np.ascontiguousarray(depth.cpu().numpy().astype(np.float32))
        if not (d_np > 0).any():
            return
        d_img = o3d.t.geometry.Image(o3c.Tensor(d_np))
        ext = np.linalg.inv(pose)
        k_mat = open3d_camera_matrix(intr)
        blocks = self.grid.compute_unique_block_coordinates(
            d_img, k_mat, o3c.Tensor(ext), 1.0, self.depth_max, self.trunc_voxels
        )
        hashmap = self.grid.hashmap()
        hashmap.activate(blocks)
        buf, _ = hashmap.find(blocks)
        self._grow(int(hashmap.capacity()) * _BLOCK**3)
        coords, flat = self.grid.voxel_coordinates_and_flattened_indices(buf)
        xyz = coords.numpy().astype(np.float64)
        flat_np = flat.numpy().astype(np.int64)
        cam = xyz @ ext[:3, :3].T + ext[:3, 3]
        z = cam[:, 2]
        front = z > 1e-6
        u = np.where(front, intr.fx * cam[:, 0] / np.where(front, z, 1) + intr.cx, -1)
        v = np.where(front, intr.fy * cam[:, 1] / np.where(front, z, 1) + intr.cy, -1)
        inside = front & (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
        ui = np.clip(u.astype(np.int64), 0, intr.width - 1)
        vi = np.clip(v.astype(np.int64), 0, intr.height - 1)
        d = np.where(inside, d_np[vi, ui], 0.0)
        sdf = d - z
        trunc = self.trunc_voxels * self.voxel
        ok = inside & (d > 0) & (d <= self.depth_max) & (sdf > -trunc)
        idx = flat_np[ok]
        tsdf_new = np.minimum(sdf[ok] / trunc, 1.0).astype(np.float32)
        tsdf = self.grid.attribute("tsdf").reshape((-1,))
        weight = self.grid.attribute("weight").reshape((-1,))
        idx_t = o3c.Tensor(idx)
        w_old = weight[idx_t].numpy()
        t_old = tsdf[idx_t].numpy()
        tsdf[idx_t] = o3c.Tensor(((t_old * w_old + tsdf_new) / (w_old + 1)).astype(np.float32))
        weight[idx_t] = o3c.Tensor((w_old + 1).astype(np.float32))
        # features of the voxels on the surface: running mean in the side table
        near = ok & (np.abs(sdf) < self.surface * self.voxel)
        if near.any():
            fmap = self.feature_map(rgb)
            uv = torch.from_numpy(np.stack([u[near], v[near]], axis=1).astype(np.float32))
            feats = sample_features(fmap, uv, (intr.height, intr.width))  # (n, k)
            vox = torch.from_numpy(flat_np[near])
            rows = self._row_of[vox]
            fresh = rows < 0
            if bool(fresh.any()):
                rows[fresh] = self._new_rows(int(fresh.sum()))
                self._row_of[vox[fresh]] = rows[fresh]
            n_old = self._count[rows]
            mean = self._feat[rows].float()
            self._feat[rows] = (mean + (feats - mean) / (n_old + 1)[:, None]).half()
            self._count[rows] = n_old + 1
        self.frames += 1
        self._dots = None  # the fused features changed

    @property
    def feature_voxels(self) -> int:
        """Voxels with a fused feature (rows of the side table)."""
        return self._rows

    def memory_bytes(self) -> dict[str, int]:
        """Bytes held: the TSDF grid's attributes and the feature side table."""
        cap = int(self.grid.hashmap().capacity()) * _BLOCK**3
        return {
            "tsdf_grid": cap * 8,
            "feature_table": self._rows * (self.k * 2 + 4) + self._row_of.numel() * 8,
        }

    # ------------------------------------------------------------------ readout

    def _cast(self, pose: Tensor | np.ndarray, intr: Intrinsics) -> tuple[Tensor, Tensor, Tensor]:
        """Ray cast one view: per pixel the 8 surrounding voxels' table rows and weights.

        Returns:
            ``(H, W, 8)`` int64 rows (``-1``: the voxel has no feature), ``(H, W, 8)``
            float32 trilinear weights renormalised over the voxels with a feature, and
            ``(H, W)`` bool: the pixel hit a fused surface.
        """
        import open3d.core as o3c

        pose = np.asarray(pose, dtype=np.float64)
        if pose.shape != (4, 4) or not np.isfinite(pose).all():
            raise ValueError(f"voxel_fusion: pose must be a finite (4, 4) matrix, got {pose.shape}")
        h, w = intr.height, intr.width
        if self._rows == 0:
            return (
                torch.full((h, w, 8), -1, dtype=torch.long),
                torch.zeros(h, w, 8),
                torch.zeros(h, w, dtype=torch.bool),
            )
        hashmap = self.grid.hashmap()
        blocks = hashmap.key_tensor()[hashmap.active_buf_indices()]
        res = self.grid.ray_cast(
            block_coords=blocks,
            intrinsic=open3d_camera_matrix(intr),
            extrinsic=o3c.Tensor(np.linalg.inv(pose)),
            width=w,
            height=h,
            render_attributes=["index", "interp_ratio"],
            depth_scale=1.0,
            depth_min=0.05,
            depth_max=self.depth_max,
            weight_threshold=1.0,
        )
        index = torch.from_numpy(res["index"].numpy().astype(np.int64)).reshape(h, w, 8)
        ratio = torch.from_numpy(res["interp_ratio"].numpy().astype(np.float32)).reshape(h, w, 8)
        n = self._row_of.numel()
        valid = (index >= 0) & (index < n)
        rows = torch.where(valid, self._row_of[index.clamp(0, max(n - 1, 0))], -1)
        ratio = torch.where(rows >= 0, ratio, torch.zeros_like(ratio))
        total = ratio.sum(-1)
        hit = total > 1e-6
        ratio = torch.where(hit[..., None], ratio / total.clamp(min=1e-6)[..., None], ratio)
        return rows, ratio, hit

    def _mix(self, rows: Tensor, ratio: Tensor, table: Tensor, chunk: int = 4096) -> Tensor:
        """``(P, C)``: per pixel the weighted sum of ``table`` rows (``(P, 8)`` rows, weights)."""
        out = torch.zeros(rows.shape[0], table.shape[1])
        for s in range(0, rows.shape[0], chunk):
            r, q = rows[s : s + chunk], ratio[s : s + chunk]
            vals = table[r.clamp(min=0)].float()  # (p, 8, C)
            out[s : s + chunk] = (vals * q[..., None]).sum(1)
        return out

    @torch.no_grad()
    def render_features(
        self, pose: Tensor | np.ndarray, intrinsics: Intrinsics | None = None
    ) -> Tensor:
        """``(H, W, k)`` fused features by ray casting (NaN where no surface voxel is hit)."""
        intr = intrinsics or self.intrinsics
        rows, ratio, hit = self._cast(pose, intr)
        out = torch.full((intr.height, intr.width, self.k), float("nan"))
        if bool(hit.any()):
            out[hit] = self._mix(rows[hit], ratio[hit], self._feat)
        return out

    @torch.no_grad()
    def features_at(self, pose: Tensor | np.ndarray, uv: Tensor) -> Tensor:
        """``(N, k)`` fused features at pixels ``uv`` ``(N, 2)`` of a view (NaN: no surface)."""
        rows, ratio, hit = self._cast(pose, self.intrinsics)
        col = uv[:, 0].long().clamp(0, self.intrinsics.width - 1)
        row = uv[:, 1].long().clamp(0, self.intrinsics.height - 1)
        out = torch.full((uv.shape[0], self.k), float("nan"))
        ok = hit[row, col]
        if bool(ok.any()):
            out[ok] = self._mix(rows[row, col][ok], ratio[row, col][ok], self._feat)
        return out

    def set_clicks(
        self,
        clicks: Sequence[Click],
        poses: dict[int, np.ndarray],
        rgb_of_frame,
        class_names: Sequence[str],
    ) -> None:
        """One anchor per click: the fused feature at the click (2D feature where the ray misses).

        Args:
            clicks: The clicks.
            poses: frame -> ``(4, 4)`` pose used to render the clicked frame.
            rgb_of_frame: ``frame -> (H, W, 3)`` image (the 2D fallback).
            class_names: Class order (must contain every click's class).

        Raises:
            ValueError: A click's class is not in ``class_names``, or its frame has no pose.
        """
        names = list(class_names)
        anchors, classes = [], []
        for c in clicks:
            if c.cls not in names:
                raise ValueError(f"voxel_fusion: click class {c.cls!r} is not in {names}")
            if c.frame not in poses:
                raise ValueError(f"voxel_fusion: clicked frame {c.frame} has no pose")
            f = self.features_at(poses[c.frame], torch.tensor([[c.u, c.v]]))[0]
            if not bool(torch.isfinite(f).all()):
                rgb = rgb_of_frame(c.frame)
                f = sample_features(
                    self.feature_map(rgb),
                    torch.tensor([[c.u, c.v]], dtype=torch.float32),
                    tuple(rgb.shape[:2]),
                )[0]
            anchors.append(f)
            classes.append(names.index(c.cls))
        self.class_names = names
        self.anchors = torch.stack(anchors) if anchors else torch.zeros(0, self.k)
        self.anchor_classes = torch.tensor(classes, dtype=torch.long)
        self._dots = None

    @torch.no_grad()
    def predict(self, rgb: Tensor, pose: Tensor | np.ndarray) -> Tensor:
        """``(H, W)`` int64 class per pixel of a view (``-1`` without clicks).

        Pixels whose ray hits no fused surface take the 2D nearest-click label of ``rgb``.
        """
        h, w = self.intrinsics.height, self.intrinsics.width
        check_shape(rgb, (h, w, 3), "voxel_fusion: rgb")
        if self.anchors.shape[0] == 0:
            return torch.full((h, w), -1, dtype=torch.long)
        a = F.normalize(self.anchors.float(), dim=1)  # (M, k)
        # the cosine argmax of a trilinear mix of features is the argmax of the same mix of
        # their dot products with the normalised anchors (the mix's norm is shared by every
        # anchor): one (rows, M) table instead of (H, W, k) features
        if self._dots is None or self._dots.shape[0] != self._rows:
            self._dots = self._feat[: self._rows].float() @ a.T
        rows, ratio, hit = self._cast(pose, self.intrinsics)
        out = torch.empty(h, w, dtype=torch.long)
        if bool(hit.any()):
            out[hit] = self.anchor_classes[self._mix(rows[hit], ratio[hit], self._dots).argmax(1)]
        if not bool(hit.all()):
            fmap = self.feature_map(rgb)
            dots = torch.einsum("mk,khw->mhw", a, fmap)
            up = F.interpolate(dots[None], size=(h, w), mode="bilinear", align_corners=False)[0]
            out[~hit] = self.anchor_classes[up.argmax(0)][~hit]
        return out
