"""Label heads: from clicks to a class per rendered ray (group ``label_head``).

Three readouts of the same fused map are compared:

* :class:`SemanticMLPHead` (``semantic_mlp``), the paper's: the scene network's
  semantic logits ``s``, volume-rendered (Eq. 1, ``S^ = sum_i w_i s_i``) and trained
  by cross-entropy at the clicked pixels in every mapping step (Sec. IV); the class
  is ``argmax S^``. The mapper does the training; the head only reads out.
* :class:`FeatureNNHead` (``feature_nn``): each ray takes the class of the most
  cosine-similar click in the decoded feature space ``F^ = G(sum_i w_i f_i)`` (Eq. 2);
  the click anchors are re-rendered from the current map (each click is a ray of its
  keyframe, at that keyframe's optimised pose) before predicting. This is the paper's
  2D baseline rule (Sec. IV-G) applied to fused, upsampled features.
* :class:`FeatureCosineHead` (``feature_cosine``): a cosine classifier (normalised
  weights, fixed temperature) on detached, normalised decoded features, trained by
  cross-entropy on the clicks' rendered features.

Every head has the same small protocol beyond :class:`~ffframework.interfaces.LabelHead`:
``fit(render_at_clicks, labels)`` refreshes what the head learned from the clicks'
rays rendered by the current map (a no-op for ``semantic_mlp``), ``predict(render)``
gives ``(N,)`` class ids (``-1`` while no class is defined), and ``uses`` says which
:class:`~ffframework.interfaces.RenderOutput` field it reads (``"semantics"`` or
``"feature"``) so callers can render only what is needed.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

from ffframework.interfaces import LabelHead, RenderOutput, check_shape

__all__ = [
    "ClickLabelHead",
    "SemanticMLPHead",
    "FeatureNNHead",
    "FeatureCosineHead",
    "nearest_anchor",
]


def nearest_anchor(
    features: Tensor, anchors: Tensor, anchor_classes: Tensor, chunk: int = 65536
) -> Tensor:
    """Class of the most cosine-similar anchor for each feature vector (1-NN, cosine).

    ``argmax_i cos(f, a_i) = argmax_i <f, a_i / |a_i|>`` because ``|f|`` is shared by
    all anchors, so only the anchors are normalised; the same identity makes it exact
    to upsample the dot-product maps instead of the features (see
    :mod:`ffframework.labels.baselines`).

    Args:
        features: ``(N, k)`` query features.
        anchors: ``(M, k)`` anchor features (one per click).
        anchor_classes: ``(M,)`` int64 class of each anchor.
        chunk: Rows processed at once.

    Returns:
        ``(N,)`` int64 class ids (``-1`` for every row when there is no anchor).
    """
    check_shape(features, ("N", "k"), "nearest_anchor: features")
    check_shape(anchors, ("M", "k"), "nearest_anchor: anchors")
    if anchors.shape[0] != anchor_classes.shape[0]:
        raise ValueError(
            f"nearest_anchor: {anchors.shape[0]} anchors but "
            f"{anchor_classes.shape[0]} anchor classes"
        )
    n = features.shape[0]
    if anchors.shape[0] == 0:
        return torch.full((n,), -1, dtype=torch.long, device=features.device)
    if features.shape[1] != anchors.shape[1]:
        raise ValueError(
            f"nearest_anchor: features have {features.shape[1]} channels, "
            f"anchors {anchors.shape[1]}"
        )
    a = F.normalize(anchors.float(), dim=1).to(features.device)
    cls = anchor_classes.to(features.device).long()
    out = torch.empty(n, dtype=torch.long, device=features.device)
    for s in range(0, n, chunk):
        out[s : s + chunk] = cls[(features[s : s + chunk].float() @ a.T).argmax(dim=1)]
    return out


class ClickLabelHead(LabelHead):
    """Common part of the built-in heads: class names, the fit/predict protocol.

    Args:
        feature_dim: ``k`` of the decoded features (build-time kwarg, see
            :func:`ffframework.assembly.label_head_kwargs`).
    """

    #: The :class:`RenderOutput` field the head reads.
    uses: str = "feature"

    def __init__(self, feature_dim: int = 0) -> None:
        if feature_dim < 0:
            raise ValueError(f"{type(self).__name__}: feature_dim must be >= 0, got {feature_dim}")
        self.feature_dim = int(feature_dim)
        self.class_names: list[str] = []

    def add_class(self, name: str) -> int:
        """Define class ``name`` (a no-op returning its id when it exists)."""
        if not isinstance(name, str) or not name.strip():
            raise ValueError(
                f"{type(self).__name__}: class name must be a non-empty string, got {name!r}"
            )
        if name in self.class_names:
            return self.class_names.index(name)
        self.class_names.append(name)
        return len(self.class_names) - 1

    def sync_classes(self, names: list[str]) -> None:
        """Adopt the class list of the SLAM state (``names`` must extend the current list)."""
        if list(names[: len(self.class_names)]) != self.class_names:
            raise ValueError(
                f"{type(self).__name__}: class list {names} does not extend {self.class_names}"
            )
        for n in names[len(self.class_names) :]:
            self.add_class(n)

    def fit(self, render: RenderOutput, labels: Tensor) -> None:
        """Learn from the clicks' rays rendered by the current map.

        Args:
            render: Render of the ``M`` click rays.
            labels: ``(M,)`` int64 class id of each click.
        """

    def _field(self, render: RenderOutput) -> Tensor:
        value = getattr(render, self.uses)
        if value is None:
            raise ValueError(
                f"{type(self).__name__} reads rendered {self.uses!r}, but the render has none "
                + (
                    "(is the renderer decoding features, i.e. frontend set and features=True?)"
                    if self.uses == "feature"
                    else "(has the scene network a semantic head with at least one class?)"
                )
            )
        return value


class SemanticMLPHead(ClickLabelHead):
    """The paper's semantic head: ``argmax`` of the rendered semantic logits (Eq. 1).

    The scene network's logits are trained by the mapper (cross-entropy at the clicks);
    this head only reads them out. Classes beyond the network's current logits (a class
    clicked but not yet seen by a mapping step) are never predicted.
    """

    uses = "semantics"

    def predict(self, render: RenderOutput) -> Tensor:
        """``(N,)`` class ids, ``-1`` while no class is defined."""
        n = int(render.depth.shape[0])
        if not self.class_names or render.semantics is None or render.semantics.shape[-1] == 0:
            return torch.full((n,), -1, dtype=torch.long, device=render.depth.device)
        logits = render.semantics[:, : self.num_classes]
        return logits.argmax(dim=-1)


class FeatureNNHead(ClickLabelHead):
    """1-NN cosine readout in the decoded feature space ``G(F_r)``.

    Args:
        feature_dim: ``k`` of the decoded features.
    """

    uses = "feature"

    def __init__(self, feature_dim: int = 0) -> None:
        super().__init__(feature_dim)
        self.anchors = torch.zeros(0, max(self.feature_dim, 0))
        self.anchor_classes = torch.zeros(0, dtype=torch.long)

    def fit(self, render: RenderOutput, labels: Tensor) -> None:
        """Take the clicks' rendered features as anchors (detached)."""
        feats = self._field(render).detach()
        _check_fit(feats, labels, self)
        keep = labels >= 0
        self.anchors = feats[keep].float().clone()
        self.anchor_classes = labels[keep].long().clone()

    def cosine_vectors(self) -> tuple[Tensor, Tensor]:
        """The anchors and their classes: :meth:`predict` is the most cosine-similar one's."""
        return self.anchors, self.anchor_classes.long()

    def predict(self, render: RenderOutput) -> Tensor:
        """``(N,)`` class of the most similar anchor, ``-1`` before :meth:`fit`."""
        feats = self._field(render)
        return nearest_anchor(feats.detach(), self.anchors, self.anchor_classes)


class FeatureCosineHead(ClickLabelHead):
    """Cosine classifier on detached, normalised decoded features, trained on the clicks.

    ``logits_c = temperature * <f / |f|, w_c / |w_c|>``; ``w_c`` starts at the mean
    normalised feature of class ``c``'s clicks and is refined by ``steps`` of Adam on the
    cross-entropy of the clicks (deterministic: no random initialisation).

    Args:
        feature_dim: ``k`` of the decoded features.
        temperature: Logit scale of the cosine similarities.
        steps: Adam steps per :meth:`fit`.
        lr: Adam learning rate.
        weight_decay: L2 penalty on the (normalised) weights' raw parameters.
    """

    uses = "feature"

    def __init__(
        self,
        feature_dim: int = 0,
        temperature: float = 10.0,
        steps: int = 100,
        lr: float = 0.05,
        weight_decay: float = 0.0,
    ) -> None:
        super().__init__(feature_dim)
        if temperature <= 0:
            raise ValueError(f"feature_cosine: temperature must be > 0, got {temperature}")
        if steps < 0:
            raise ValueError(f"feature_cosine: steps must be >= 0, got {steps}")
        self.temperature = float(temperature)
        self.steps = int(steps)
        self.lr = float(lr)
        self.weight_decay = float(weight_decay)
        self.weight = torch.zeros(0, max(self.feature_dim, 0))
        self.last_loss: float | None = None

    def fit(self, render: RenderOutput, labels: Tensor) -> None:
        """Train the class weights on the clicks' normalised, detached features."""
        feats = self._field(render).detach().float()
        _check_fit(feats, labels, self)
        keep = labels >= 0
        x = F.normalize(feats[keep], dim=1)
        y = labels[keep].long().to(x.device)
        c = self.num_classes
        if x.shape[0] == 0 or c == 0:
            self.weight = torch.zeros(0, feats.shape[1], device=feats.device)
            return
        w0 = torch.zeros(c, x.shape[1], device=x.device).index_add_(0, y, x)
        # a class without a click (defined by name only) starts at a zero vector
        w = torch.nn.Parameter(w0)
        opt = torch.optim.Adam([w], lr=self.lr, weight_decay=self.weight_decay)
        loss = None
        with torch.enable_grad():
            for _ in range(self.steps):
                opt.zero_grad()
                logits = self.temperature * x @ F.normalize(w, dim=1).T
                loss = F.cross_entropy(logits, y)
                loss.backward()
                opt.step()
        self.last_loss = None if loss is None else float(loss.detach())
        self.weight = w.detach().clone()

    def logits(self, features: Tensor) -> Tensor:
        """``(N, C)`` cosine logits of ``(N, k)`` features."""
        return (
            self.temperature
            * F.normalize(features.float(), dim=1)
            @ F.normalize(self.weight.to(features.device), dim=1).T
        )

    def cosine_vectors(self) -> tuple[Tensor, Tensor]:
        """The class weights and class ids: :meth:`predict` is the most cosine-similar one's."""
        return self.weight, torch.arange(self.weight.shape[0], dtype=torch.long)

    def predict(self, render: RenderOutput) -> Tensor:
        """``(N,)`` class ids, ``-1`` before :meth:`fit`."""
        feats = self._field(render).detach()
        if self.weight.shape[0] == 0:
            return torch.full((feats.shape[0],), -1, dtype=torch.long, device=feats.device)
        return self.logits(feats).argmax(dim=1)


def _check_fit(feats: Tensor, labels: Tensor, head: ClickLabelHead) -> None:
    check_shape(labels, (feats.shape[0],), f"{type(head).__name__}.fit: labels (one per click ray)")
    if labels.numel() and int(labels.max()) >= head.num_classes:
        raise ValueError(
            f"{type(head).__name__}.fit: label {int(labels.max())} but only {head.num_classes} "
            f"classes are defined ({head.class_names}); call add_class first"
        )
    if head.feature_dim and feats.shape[1] != head.feature_dim:
        raise ValueError(
            f"{type(head).__name__}: built for feature_dim={head.feature_dim} but the rendered "
            f"features have {feats.shape[1]} channels"
        )
