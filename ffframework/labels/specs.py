"""Plugin specs of the built-in label heads (no torch import).

Every head is built with the build-time kwarg ``feature_dim`` (``k`` of the decoded
features, see :func:`ffframework.assembly.label_head_kwargs`).
"""

from __future__ import annotations

from dataclasses import dataclass

from ffframework.plugins.spec import PluginSpec


@dataclass
class SemanticMLPConfig:
    """Config of :class:`ffframework.labels.heads.SemanticMLPHead` (argmax of rendered logits)."""

    _target_: str = "ffframework.labels.heads.SemanticMLPHead"


@dataclass
class FeatureNNConfig:
    """Config of :class:`ffframework.labels.heads.FeatureNNHead` (nearest click in G's space)."""

    _target_: str = "ffframework.labels.heads.FeatureNNHead"


@dataclass
class FeatureCosineConfig:
    """Config of :class:`ffframework.labels.heads.FeatureCosineHead`.

    Attributes:
        temperature: Logit scale of the cosine similarities.
        steps: Adam steps each time the head is refitted on the clicks.
        lr: Adam learning rate.
        weight_decay: L2 penalty of the class weights.
    """

    _target_: str = "ffframework.labels.heads.FeatureCosineHead"
    temperature: float = 10.0
    steps: int = 100
    lr: float = 0.05
    weight_decay: float = 0.0


SPECS: list[PluginSpec] = [
    PluginSpec(
        "label_head",
        "semantic_mlp",
        SemanticMLPConfig,
        "the paper's semantic logits of the scene MLP, trained by cross-entropy at the clicks",
    ),
    PluginSpec(
        "label_head",
        "feature_nn",
        FeatureNNConfig,
        "class of the most cosine-similar click in the decoded feature space G(latent)",
    ),
    PluginSpec(
        "label_head",
        "feature_cosine",
        FeatureCosineConfig,
        "cosine classifier on detached normalised decoded features, trained on the clicks",
        smoke_overrides={"steps": 2},
    ),
]
