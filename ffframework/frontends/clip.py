"""CLIP ViT dense features (the MaskCLIP recipe) and CLIP text embeddings, from a user's checkpoint.

No CLIP weights install from the registries this project can reach, so the option loads a
Hugging Face ``CLIPModel`` folder the user names (``frontend.weights=DIR``: ``config.json``,
``model.safetensors`` or ``pytorch_model.bin``, and the tokenizer's ``vocab.json`` +
``merges.txt``); ``transformers`` builds the model and tokenizer, strictly offline
(``local_files_only=True``): nothing is downloaded.

Dense features follow MaskCLIP (Zhou, Loy, Dai, "Extract Free Dense Labels from CLIP",
ECCV 2022, Sec. 3.2): CLIP's image embedding is the class token after the last block,
``proj(ln_post(x_cls))``; the class token mixes every patch through attention, so a patch's
own token after the last block is not in the text-aligned space. MaskCLIP instead takes
each patch's *value* embedding of the last attention block, sends it through the block's
output projection (no attention mixing, no residual, no MLP), then the final LayerNorm and
the visual projection:

``f_i = W_proj · ln_post(W_out · W_v · ln_1(x_i) + b)``, ``x_i`` the patch token entering
the last block,

so every patch lands in the space of the text embeddings and ``cos(f_i, t)`` scores phrase
``t`` at patch ``i``. The position embeddings are interpolated bicubically to the patch
grid (the library's ``interpolate_pos_encoding``). Features are ``projection_dim``-d
(512 for ViT-B, 768 for ViT-L), stride ``patch_size``, each cell of norm ``sqrt(d)`` by
default (unit RMS per channel).

Text embeddings follow CLIP's zero-shot recipe (Radford et al. 2021, Sec. 3.1.4): each
phrase is put into every prompt template, embedded (``get_text_features``), normalised,
averaged over the templates and normalised again.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

from ffframework.frontends.base import FrozenFrontEnd, check_border
from ffframework.frontends.clip_weights import check_checkpoint_dir, check_transformers
from ffframework.frontends.specs import CLIP_TEMPLATES

NAME = "clip"
#: CLIP's own image normalisation (OpenAI preprocessing), used unless the folder's
#: ``preprocessor_config.json`` gives others.
CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)
DEFAULT_TEMPLATES = CLIP_TEMPLATES


def _transformers() -> Any:
    """The ``transformers`` module, with one clear line when it is missing."""
    check_transformers()
    import transformers

    transformers.utils.logging.disable_progress_bar()
    return transformers


def load_clip_model(weights: str | os.PathLike[str] | None, option: str = "frontend.weights"):
    """The ``CLIPModel`` of a checkpoint folder, offline, float32, eval mode, frozen.

    Raises:
        ValueError / FileNotFoundError: See :func:`check_checkpoint_dir`; also a folder whose
            config is not a CLIP model.
        ImportError: ``transformers`` is not installed.
    """
    path = check_checkpoint_dir(weights, option)
    tf = _transformers()
    try:
        config = json.loads((path / "config.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{option}={str(path)!r}: config.json is not readable JSON") from exc
    if not isinstance(config, dict) or config.get("model_type") != "clip":
        kind = config.get("model_type") if isinstance(config, dict) else None
        raise ValueError(
            f"{option}={str(path)!r} holds a {kind!r} model, expected a Hugging Face CLIPModel "
            "(model_type 'clip'; docs/frontends.md shows how to convert an OpenCLIP checkpoint)"
        )
    try:
        model = tf.CLIPModel.from_pretrained(str(path), local_files_only=True, dtype=torch.float32)
    except Exception as exc:  # noqa: BLE001 - re-raised with the option named
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"{option}={str(path)!r}: cannot load the CLIPModel: {first}") from exc
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return model


def load_clip_tokenizer(weights: str | os.PathLike[str] | None, option: str = "frontend.weights"):
    """The checkpoint folder's ``CLIPTokenizer`` (``vocab.json`` + ``merges.txt``), offline."""
    path = check_checkpoint_dir(weights, option)
    tf = _transformers()
    missing = [f for f in ("vocab.json", "merges.txt") if not (path / f).is_file()]
    if missing:
        raise FileNotFoundError(
            f"{option}={str(path)!r} has no tokenizer ({', '.join(missing)} missing); text "
            "queries need the CLIP tokenizer files saved beside the model"
        )
    try:
        return tf.CLIPTokenizer.from_pretrained(str(path), local_files_only=True)
    except Exception as exc:  # noqa: BLE001 - re-raised with the option named
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(
            f"{option}={str(path)!r}: cannot load the CLIP tokenizer: {first}"
        ) from exc


def _normalisation(path: Path) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Image mean/std from ``preprocessor_config.json`` when it gives them, else CLIP's own."""
    pre = path / "preprocessor_config.json"
    if pre.is_file():
        try:
            info = json.loads(pre.read_text())
            mean, std = info.get("image_mean"), info.get("image_std")
            if (
                isinstance(mean, list)
                and isinstance(std, list)
                and len(mean) == len(std) == 3
                and all(isinstance(v, int | float) and v > 0 for v in std)
            ):
                return tuple(float(v) for v in mean), tuple(float(v) for v in std)
        except (OSError, json.JSONDecodeError, AttributeError):
            pass
    return CLIP_MEAN, CLIP_STD


def parse_phrases(text: str | Sequence[str]) -> list[str]:
    """Phrases of a text query: ``"mug, chair"`` or a list; stripped, empty ones refused.

    Raises:
        ValueError: No phrase, an empty phrase, or a phrase given twice.
    """
    items = text.split(",") if isinstance(text, str) else [str(t) for t in text]
    phrases = [" ".join(t.split()) for t in items]
    if not phrases or any(not p for p in phrases):
        raise ValueError(
            f"text query {text!r}: give comma-separated non-empty phrases, e.g. text='mug,chair'"
        )
    seen = [p for i, p in enumerate(phrases) if p in phrases[:i]]
    if seen:
        raise ValueError(f"text query {text!r}: phrase {seen[0]!r} is given twice")
    return phrases


class ClipTextEncoder:
    """Text embeddings of phrases in a CLIP model's joint space (CLIP's prompt ensembling).

    Args:
        model: A ``transformers`` ``CLIPModel``.
        tokenizer: Its ``CLIPTokenizer``.
        templates: Prompt templates, each with one ``{}``.
    """

    def __init__(self, model: Any, tokenizer: Any, templates: Sequence[str] = DEFAULT_TEMPLATES):
        templates = [str(t) for t in templates]
        if not templates or any(t.count("{}") != 1 for t in templates):
            raise ValueError(
                f"{NAME}: text templates must each contain exactly one '{{}}', got {templates}"
            )
        self.model = model
        self.tokenizer = tokenizer
        self.templates = templates
        self.dim = int(model.config.projection_dim)

    @classmethod
    def from_folder(
        cls,
        weights: str | os.PathLike[str] | None,
        templates: Sequence[str] = DEFAULT_TEMPLATES,
        option: str = "frontend.weights",
    ) -> ClipTextEncoder:
        """Load model and tokenizer of a checkpoint folder (offline)."""
        return cls(
            load_clip_model(weights, option), load_clip_tokenizer(weights, option), templates
        )

    @torch.no_grad()
    def embed_prompts(self, prompts: Sequence[str]) -> Tensor:
        """``(P, d)`` unnormalised ``get_text_features`` of ready-made prompts."""
        max_len = int(self.model.config.text_config.max_position_embeddings)
        tok = self.tokenizer(
            list(prompts), padding=True, truncation=True, max_length=max_len, return_tensors="pt"
        )
        dev = next(self.model.parameters()).device
        out = self.model.get_text_features(
            input_ids=tok["input_ids"].to(dev), attention_mask=tok["attention_mask"].to(dev)
        )
        emb = out if isinstance(out, Tensor) else out.pooler_output
        return emb.float()

    @torch.no_grad()
    def embed(self, phrases: Sequence[str]) -> Tensor:
        """``(Q, d)`` unit text embedding of each phrase, averaged over the templates."""
        phrases = parse_phrases(phrases)
        prompts = [t.format(p) for p in phrases for t in self.templates]
        emb = F.normalize(self.embed_prompts(prompts), dim=-1)
        emb = emb.view(len(phrases), len(self.templates), -1).mean(dim=1)
        return F.normalize(emb, dim=-1)


class ClipFrontEnd(FrozenFrontEnd):
    """MaskCLIP dense features of a CLIP ViT (``projection_dim``-d, stride ``patch_size``).

    Args:
        weights: Hugging Face ``CLIPModel`` folder (required).
        scale: Resolution factor of the resize rule (input rounded to multiples of the patch).
        ignore_border: ``(rows, cols)`` output cells to skip (no padding: default none).
        normalize: Every cell scaled to norm ``sqrt(d)`` (unit RMS per channel, the scale of
            the other front-ends' features that the feature-loss weight was set for); the
            text readout is a cosine, blind to it. False: the projection's own norms.
        templates: Prompt templates of :meth:`embed_text`.

    Raises:
        ValueError: ``weights`` not given or not a CLIP model (one line naming the option).
        FileNotFoundError: The folder or its files are missing.
        ImportError: ``transformers`` is not installed.
    """

    def __init__(
        self,
        weights: str | None = None,
        scale: float = 1.0,
        ignore_border: Sequence[int] = (0, 0),
        normalize: bool = True,
        templates: Sequence[str] = DEFAULT_TEMPLATES,
    ) -> None:
        super().__init__()
        self.name = NAME
        model = load_clip_model(weights, "frontend.weights")
        path = Path(str(weights)).expanduser()
        self.weights_path = str(path)
        vision = model.vision_model
        if not hasattr(vision, "embeddings") or not hasattr(vision.embeddings, "patch_size"):
            raise ValueError(f"frontend.weights={self.weights_path!r}: not a CLIP ViT model")
        self.vision = vision
        self.visual_projection = model.visual_projection
        self.feature_dim = int(model.config.projection_dim)
        self.stride = int(vision.embeddings.patch_size)
        self.scale = float(scale)
        self.ignore_border = check_border(ignore_border, NAME)
        self.normalize = bool(normalize)
        self.templates = tuple(str(t) for t in templates)
        ClipTextEncoder(model, None, self.templates)  # validates the templates now
        self._model = [model]  # the text tower, kept out of this module's parameters
        self._text: ClipTextEncoder | None = None
        mean, std = _normalisation(path)
        self.register_buffer("mean", torch.tensor(mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(std).view(1, 3, 1, 1), persistent=False)
        # a buffer, so the feature cache's fingerprint (which hashes every tensor) tells
        # normalised from raw features apart
        self.register_buffer(
            "normalize_flag", torch.tensor(float(self.normalize)), persistent=False
        )
        self.freeze()

    def last_block_input(self, pixels: Tensor) -> Tensor:
        """``(B, 1 + N, D)`` tokens entering the last block (class token first)."""
        vision = self.vision
        h = vision.embeddings(pixels, interpolate_pos_encoding=True)
        h = vision.pre_layrnorm(h)
        for layer in vision.encoder.layers[:-1]:
            h = layer(h, None)
            h = h[0] if isinstance(h, tuple) else h
        return h

    def dense_tokens(self, tokens: Tensor) -> Tensor:
        """MaskCLIP's value path of the last block: ``(B, 1 + N, D) -> (B, N, d)``."""
        last = self.vision.encoder.layers[-1]
        attn = last.self_attn
        v = attn.out_proj(attn.v_proj(last.layer_norm1(tokens[:, 1:])))
        return self.visual_projection(self.vision.post_layernorm(v))

    def extract(self, rgb: Tensor) -> Tensor:
        """CLIP normalisation, then MaskCLIP features ``(B, d, H_r/p, W_r/p)``."""
        b, _, h, w = rgb.shape
        feats = self.dense_tokens(self.last_block_input((rgb - self.mean) / self.std))
        if self.normalize:  # norm sqrt(d): unit RMS per channel, the scale the feature loss
            feats = F.normalize(feats, dim=-1) * math.sqrt(self.feature_dim)  # weight is set for
        return feats.transpose(1, 2).reshape(
            b, self.feature_dim, h // self.stride, w // self.stride
        )

    def text_encoder(self) -> ClipTextEncoder:
        """The checkpoint's text encoder (its tokenizer loaded on first use)."""
        if self._text is None:
            tok = load_clip_tokenizer(self.weights_path, "frontend.weights")
            self._text = ClipTextEncoder(self._model[0], tok, self.templates)
        return self._text

    def embed_text(self, phrases: Sequence[str]) -> Tensor:
        """``(Q, d)`` unit text embeddings of ``phrases`` (see :class:`ClipTextEncoder`)."""
        return self.text_encoder().embed(phrases)
