"""Open-vocabulary text queries on a fused map: a phrase defines a class, as a click does.

A map fused with a vision-language front-end (``frontend=clip``: MaskCLIP features, which
live in CLIP's joint image-text space) is queried with phrases: each phrase is embedded by
the same checkpoint's text tower (prompt templates, :class:`ffframework.frontends.clip.
ClipTextEncoder`), and every rendered ray's decoded feature ``F^ = G(sum_i w_i f_i)``
(paper Eq. 2) is scored by its cosine with each phrase's embedding. A ray takes the best
phrase when that cosine reaches ``threshold``; below it the ray is *unlabelled* (a text
query names what to find, it does not have to cover everything).

Text and clicks mix in one query set: the phrases' classes come after the map's clicked
classes (a phrase equal to a clicked class name is that class). A ray is labelled by the
text queries where one reaches the threshold, and by the clicks (the semantic head,
Sec. IV) everywhere else; without clicks, everywhere else is unlabelled. The cosine of a
text embedding with image features (CLIP's modality gap puts it around 0.2-0.35 for a
match with real weights) is not comparable with the cosine between two image features, so
the two readouts are not ranked against each other: a text query marks what it finds,
clicks classify the rest.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

from ffframework.frontends.clip import ClipTextEncoder, parse_phrases
from ffframework.frontends.specs import CLIP_TEMPLATES
from ffframework.interfaces import check_shape

__all__ = [
    "CLIP_TARGET",
    "TextQuerySettings",
    "TextQueries",
    "text_scores",
    "text_labels",
    "map_frontend_config",
    "text_encoder_for_map",
    "combine_with_clicks",
    "segment_frames_with_text",
]

#: ``_target_`` of ``frontend=clip``: the front-end a map must be fused with for text queries.
CLIP_TARGET = "ffframework.frontends.clip.ClipFrontEnd"


@dataclass
class TextQuerySettings:
    """Text queries (``text.*`` of ``conf/label.yaml``).

    Attributes:
        threshold: Cosine between a ray's decoded feature and a phrase embedding from which
            the ray takes that phrase; below it the ray is unlabelled (or the clicks decide).
        weights: CLIP checkpoint folder of the text tower; None: the map's ``frontend.weights``.
        templates: Prompt templates (each with one ``{}``); None: the map's front-end's.
    """

    threshold: float = 0.2
    weights: str | None = None
    templates: list[str] | None = field(default=None)

    def __post_init__(self) -> None:
        if not isinstance(self.threshold, int | float) or not math.isfinite(self.threshold):
            raise ValueError(f"text.threshold must be a finite number, got {self.threshold!r}")
        if not -1.0 <= float(self.threshold) <= 1.0:
            raise ValueError(f"text.threshold is a cosine in [-1, 1], got {self.threshold}")


def text_scores(features: Tensor, embeddings: Tensor) -> Tensor:
    """``(N, Q)`` cosine of each ``(N, k)`` feature with each ``(Q, k)`` phrase embedding.

    A zero feature (a ray that rendered nothing) scores 0 with every phrase.
    """
    check_shape(features, ("N", "k"), "text query: features")
    check_shape(embeddings, ("Q", features.shape[1]), "text query: phrase embeddings")
    f = F.normalize(features.float(), dim=1)
    return f @ F.normalize(embeddings.float().to(f.device), dim=1).T


def text_labels(scores: Tensor, threshold: float) -> Tensor:
    """``(N,)`` best phrase of each row of ``(N, Q)`` scores, ``-1`` below ``threshold``."""
    if scores.shape[1] == 0:
        return torch.full((scores.shape[0],), -1, dtype=torch.long, device=scores.device)
    best, idx = scores.max(dim=1)
    return torch.where(best >= threshold, idx, torch.full_like(idx, -1))


def map_frontend_config(data: dict[str, Any]) -> dict[str, Any]:
    """The ``frontend`` section of a saved map's run config, as plain data (nothing imported)."""
    import yaml

    text = data.get("config")
    run: Any = {}
    if isinstance(text, str):
        try:
            run = yaml.safe_load(text) or {}
        except yaml.YAMLError:
            run = {}
    elif isinstance(text, dict):
        run = text
    node = run.get("frontend") if isinstance(run, dict) else None
    return dict(node) if isinstance(node, dict) else {}


def text_encoder_for_map(
    data: dict[str, Any], weights: str | None = None, templates: Sequence[str] | None = None
) -> ClipTextEncoder:
    """The CLIP text tower that matches a saved map's features.

    Args:
        data: The map's payload (``SavedMap.data``).
        weights: Checkpoint folder; None takes the map's ``frontend.weights``.
        templates: Prompt templates; None takes the map's front-end's (or CLIP's defaults).

    Raises:
        ValueError: The map was not fused with ``frontend=clip`` and no ``weights`` is given,
            or the text embeddings' size differs from the map's feature size.
    """
    fe = map_frontend_config(data)
    is_clip = fe.get("_target_") == CLIP_TARGET
    if weights is None:
        if not is_clip:
            raise ValueError(
                "text queries need a map fused with frontend=clip (this map's front-end is "
                f"{fe.get('_target_', 'unknown')!r}); or give text.weights=DIR of the CLIP "
                "checkpoint whose image features the map holds"
            )
        weights = fe.get("weights")
        option = "the map's frontend.weights (override with text.weights=DIR)"
    else:
        option = "text.weights"
    if templates is None:
        templates = fe.get("templates") if is_clip and fe.get("templates") else CLIP_TEMPLATES
    enc = ClipTextEncoder.from_folder(weights, templates, option=option)
    k = int(data.get("feature_dim", 0))
    if enc.dim != k:
        raise ValueError(
            f"text queries: the CLIP checkpoint embeds text in {enc.dim} dims but the map's "
            f"features have {k}; use the checkpoint the map was fused with"
        )
    return enc


class TextQueries:
    """Phrases, their embeddings and the threshold: classify decoded features by text.

    Args:
        phrases: ``"mug,chair"`` or a list.
        embeddings: ``(Q, k)`` embedding of each phrase.
        threshold: See :class:`TextQuerySettings`.
    """

    def __init__(self, phrases: str | Sequence[str], embeddings: Tensor, threshold: float) -> None:
        self.phrases = parse_phrases(phrases)
        check_shape(embeddings, (len(self.phrases), "k"), "text query: phrase embeddings")
        self.embeddings = embeddings.detach().float().cpu()
        self.threshold = float(TextQuerySettings(threshold=threshold).threshold)

    @classmethod
    def encode(
        cls, encoder: ClipTextEncoder, phrases: str | Sequence[str], threshold: float
    ) -> TextQueries:
        """Embed ``phrases`` with ``encoder``."""
        phrases = parse_phrases(phrases)
        return cls(phrases, encoder.embed(phrases), threshold)

    def scores(self, features: Tensor) -> Tensor:
        """``(N, Q)`` cosines of ``(N, k)`` decoded features."""
        return text_scores(features, self.embeddings)

    def labels(self, features: Tensor) -> Tensor:
        """``(N,)`` phrase index per feature, ``-1`` below the threshold."""
        return text_labels(self.scores(features), self.threshold)

    def class_names(self, clicked: Sequence[str]) -> list[str]:
        """The query set's class list: the clicked classes, then the new phrases."""
        return list(clicked) + [p for p in self.phrases if p not in clicked]

    def class_ids(self, clicked: Sequence[str]) -> Tensor:
        """``(Q,)`` class id of each phrase in :meth:`class_names`."""
        names = self.class_names(clicked)
        return torch.tensor([names.index(p) for p in self.phrases], dtype=torch.long)

    def label_view(
        self, feature: Tensor, clicked: Sequence[str], click_ids: np.ndarray | None
    ) -> np.ndarray:
        """``(H, W)`` class ids of a rendered view (``-1`` unlabelled).

        Args:
            feature: ``(H, W, k)`` decoded features of the view.
            clicked: The map's clicked class names.
            click_ids: ``(H, W)`` the clicks' readout of the same view, or None.
        """
        h, w, k = feature.shape
        idx = self.labels(feature.reshape(h * w, k)).reshape(h, w)
        ids = self.class_ids(clicked)[idx.clamp(min=0)]
        text = torch.where(idx >= 0, ids, torch.full_like(ids, -1)).numpy().astype(np.int64)
        return combine_with_clicks(text, click_ids)


def combine_with_clicks(text_ids: np.ndarray, click_ids: np.ndarray | None) -> np.ndarray:
    """Text labels where a phrase reached its threshold, the clicks' labels elsewhere."""
    if click_ids is None:
        return text_ids
    if click_ids.shape != text_ids.shape:
        raise ValueError(
            f"text and click readouts differ in size: {text_ids.shape} vs {click_ids.shape}"
        )
    return np.where(text_ids >= 0, text_ids, click_ids).astype(np.int64)


@torch.no_grad()
def segment_frames_with_text(
    m: Any, frames: Sequence[int], queries: TextQueries, downscale: int = 2
) -> dict[int, np.ndarray]:
    """``{frame: (h, w) int64 class ids}`` of a saved map's views by text (and clicks).

    Ids index :meth:`TextQueries.class_names` of the map's clicked classes; ``-1`` is
    unlabelled. Each view is rendered once: its decoded features for the phrases, its
    semantic logits for the clicked classes (when the map has any).

    Args:
        m: A :class:`ffframework.mapfile.saved.SavedMap`.
        frames: Frames with a pose in the map.
        queries: The phrases.
        downscale: Views at ``1/downscale`` resolution.
    """
    from ffframework.viz.render import render_view

    if downscale < 1:
        raise ValueError(f"render_downscale must be >= 1, got {downscale}")
    c = len(m.class_names)
    out = {}
    for f in frames:
        kf = m.keyframe_of(int(f))
        K = kf.intrinsics if kf is not None else m.intrinsics
        small = K.scaled(max(1, K.width // downscale), max(1, K.height // downscale))
        r = render_view(m.scene, m.renderer, small, m.pose_of(int(f)), m.near, m.far)
        feature = r.get("feature")
        if feature is None:
            raise ValueError(
                f"{m.path}: the map renders no decoded features, so text cannot query it "
                "(was it fused with features=true?)"
            )
        sem = r.get("semantics")
        click_ids = None
        if c and m.clicks and sem is not None and sem.shape[-1] > 0:
            click_ids = sem[..., :c].argmax(dim=-1).numpy().astype(np.int64)
        out[int(f)] = queries.label_view(feature, m.class_names, click_ids)
    return out
