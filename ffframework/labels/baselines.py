"""The paper's unfused baseline, ``feature_knn_2d`` (Sec. IV-G).

"We query F(I_0) using bilinear interpolation at spatial positions zeta_i to obtain
anchor features f_i = F(I_0)[zeta_i]. To classify pixels in a target image I_j, we
pass it through the feature extractor F(I_j) and assign a class label in a
one-nearest-neighbour classification manner, for each pixel based on the
feature-metric distance to the anchor set {f_i}. Cosine similarity performed best."

Each click's anchor is read from the front-end map of *its own* frame (the paper
clicks on frame 0 only; several click frames are allowed here). Target pixels are
classified at full resolution: the cosine-argmax over anchors of a bilinearly
upsampled feature equals the argmax of the bilinearly upsampled dot products with
the *normalised* anchors (the feature's norm is shared by every anchor and
interpolation is linear), so the ``(M, H', W')`` dot-product maps are upsampled
instead of the ``(k, H, W)`` features: exact, and ``k / M`` times cheaper.

The other baseline, ``ilabel`` (the same neural field without learned features:
geometry and colour, a semantic head on top), is a configuration of the online
system, see :mod:`ffframework.eval.protocols`.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

from ffframework.datasets.clicks import Click
from ffframework.frontends.sampling import sample_features
from ffframework.interfaces import FrontEnd, check_shape

__all__ = ["FeatureKNN2D"]


class FeatureKNN2D:
    """1-NN cosine classification of 2D front-end features against click anchors.

    Args:
        frontend: A frozen front-end (``forward((B, 3, H, W)) -> (B, k, H', W')``).
        device: Where the front-end runs.

    Attributes:
        class_names: Classes in id order (the order of first appearance in the clicks).
        anchors: ``(M, k)`` anchor features, one per click.
        anchor_classes: ``(M,)`` int64 class id of each anchor.
        centre: ``(k,)`` subtracted from the anchors (already) and from every queried
            feature before the cosine comparison, or None (raw features, the paper's).
        clicked_mean: ``(k,)`` mean feature of the clicked frames (what :meth:`set_clicks`
            centres on), or None before any click.
    """

    name = "feature_knn_2d"

    def __init__(self, frontend: FrontEnd, device: torch.device | str = "cpu") -> None:
        self.frontend = frontend.to(device).eval()
        self.device = torch.device(device)
        self.class_names: list[str] = []
        self.anchors = torch.zeros(0, int(frontend.feature_dim))
        self.anchor_classes = torch.zeros(0, dtype=torch.long)
        self.centre: Tensor | None = None
        self.clicked_mean: Tensor | None = None

    @torch.no_grad()
    def feature_map(self, rgb: Tensor) -> Tensor:
        """``(k, H', W')`` float32 front-end map of an ``(H, W, 3)`` image in [0, 1]."""
        check_shape(rgb, ("H", "W", 3), "feature_knn_2d: rgb")
        x = rgb.to(self.device, torch.float32).permute(2, 0, 1)[None]
        return self.frontend(x)[0].float()

    def set_clicks(
        self,
        clicks: Sequence[Click],
        rgb_of_frame: Callable[[int], Tensor],
        class_names: Sequence[str] | None = None,
        centre: bool = False,
    ) -> None:
        """Read one anchor per click from its frame's feature map (bilinear, at the click).

        Args:
            clicks: The clicks.
            rgb_of_frame: ``frame index -> (H, W, 3)`` image of that frame.
            class_names: Class order to use (must contain every click's class); by default
                the order of first appearance.
            centre: Compare features after subtracting the mean feature of the clicked
                frames (:attr:`centre`); False: the paper's raw features.
        """
        names = list(class_names) if class_names is not None else []
        for c in clicks:
            if c.cls not in names:
                if class_names is not None:
                    raise ValueError(f"feature_knn_2d: click class {c.cls!r} is not in {names}")
                names.append(c.cls)
        self.class_names = names
        anchors, classes, fmaps = [], [], []
        by_frame: dict[int, list[Click]] = {}
        for c in clicks:
            by_frame.setdefault(c.frame, []).append(c)
        for frame, cs in by_frame.items():
            rgb = rgb_of_frame(frame)
            fmap = self.feature_map(rgb)
            fmaps.append(fmap)
            uv = torch.tensor([[c.u, c.v] for c in cs], dtype=torch.float32, device=fmap.device)
            anchors.append(sample_features(fmap, uv, tuple(rgb.shape[:2])))
            classes += [names.index(c.cls) for c in cs]
        k = int(self.frontend.feature_dim)
        self.anchors = torch.cat(anchors) if anchors else torch.zeros(0, k, device=self.device)
        self.anchor_classes = torch.tensor(classes, dtype=torch.long, device=self.anchors.device)
        self.centre = None
        # the mean feature of the clicked frames: all the baseline has seen
        self.clicked_mean = torch.cat([f.flatten(1) for f in fmaps], 1).mean(1) if fmaps else None
        if centre and self.clicked_mean is not None:
            self.centre_on(self.clicked_mean)

    def centred_copy(self) -> FeatureKNN2D:
        """A baseline with the same front-end and clicks, centred on :attr:`clicked_mean`."""
        if self.centre is not None or self.clicked_mean is None:
            raise ValueError("feature_knn_2d: centred_copy needs raw anchors from set_clicks")
        other = copy.copy(self)  # shares the front-end; centre_on gives it its own anchors
        other.centre_on(self.clicked_mean)
        return other

    def centre_on(self, mean: Tensor) -> None:
        """Compare features less ``mean`` ``(k,)`` from now on (the anchors are shifted now)."""
        self.centre = mean.to(self.anchors)
        self.anchors = self.anchors - self.centre

    @torch.no_grad()
    def predict(self, rgb: Tensor) -> Tensor:
        """``(H, W)`` int64 class per pixel of an ``(H, W, 3)`` image (``-1`` without clicks)."""
        h, w = int(rgb.shape[0]), int(rgb.shape[1])
        if self.anchors.shape[0] == 0:
            return torch.full((h, w), -1, dtype=torch.long)
        return self.classify_map(self.feature_map(rgb), (h, w))

    @torch.no_grad()
    def classify_map(self, fmap: Tensor, hw: tuple[int, int]) -> Tensor:
        """``(H, W)`` int64 class per pixel of an image whose front-end map is ``fmap``.

        Args:
            fmap: ``(k, H', W')`` front-end map (:meth:`feature_map`), shared by several
                baselines of one image (raw and centred).
            hw: ``(H, W)``, the image's size.
        """
        h, w = hw
        if self.anchors.shape[0] == 0:
            return torch.full((h, w), -1, dtype=torch.long)
        if self.centre is not None:
            fmap = fmap - self.centre.to(fmap)[:, None, None]
        a = F.normalize(self.anchors.float(), dim=1)  # (M, k)
        dots = torch.einsum("mk,khw->mhw", a, fmap)  # (M, H', W')
        # upsampling convention = frontends.sampling (cell centres at (j + 0.5) W / W')
        up = F.interpolate(dots[None], size=(h, w), mode="bilinear", align_corners=False)[0]
        return self.anchor_classes[up.argmax(dim=0)].cpu()
