"""Tiny random CLIP checkpoints in the Hugging Face folder format (tests, smoke builds, timing).

:func:`write_clip_checkpoint` saves a seeded random ``CLIPModel`` with
``save_pretrained`` and writes a byte-level BPE tokenizer beside it (``vocab.json`` of
the 256 byte symbols, each also with CLIP's end-of-word marker ``</w>``, the two special
tokens, and ``merges.txt`` with a few merges), so that ``frontend=clip`` and text queries
run without any real weights and without a download.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch

START, END = "<|startoftext|>", "<|endoftext|>"


def _byte_symbols() -> list[str]:
    """GPT-2/CLIP's reversible byte -> unicode table, in byte order."""
    bs = list(range(ord("!"), ord("~") + 1))
    bs += list(range(ord("¡"), ord("¬") + 1)) + list(range(ord("®"), ord("ÿ") + 1))
    cs = bs[:]
    n = 0
    for b in range(256):
        if b not in bs:
            bs.append(b)
            cs.append(256 + n)
            n += 1
    table = dict(zip(bs, cs, strict=True))
    return [chr(table[b]) for b in range(256)]


def write_clip_tokenizer(path: str | os.PathLike[str], merges: tuple[str, ...] = ()) -> int:
    """Write ``vocab.json`` + ``merges.txt`` of a small byte-level CLIP BPE; returns its size.

    Args:
        path: Folder (created).
        merges: Extra merges ``"a b"`` (each adds the merged symbol to the vocabulary).
    """
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    syms = _byte_symbols()
    vocab_list = syms + [s + "</w>" for s in syms]
    merge_lines = []
    for m in merges:
        a, b = m.split()
        merge_lines.append(f"{a} {b}")
        if a + b not in vocab_list:
            vocab_list.append(a + b)
    vocab_list += [START, END]
    vocab = {tok: i for i, tok in enumerate(vocab_list)}
    (path / "vocab.json").write_text(json.dumps(vocab, ensure_ascii=False))
    (path / "merges.txt").write_text("#version: 0.2\n" + "".join(m + "\n" for m in merge_lines))
    return len(vocab)


def tiny_clip_config(
    vocab_size: int,
    eos_token_id: int,
    bos_token_id: int,
    hidden: int = 32,
    layers: int = 2,
    heads: int = 2,
    patch_size: int = 4,
    image_size: int = 32,
    projection_dim: int = 16,
    text_hidden: int = 32,
    text_layers: int | None = None,
    intermediate: int | None = None,
) -> Any:
    """A small ``CLIPConfig`` (vision and text towers of ``layers`` blocks).

    ``text_layers`` (default ``layers``) and ``intermediate`` (default ``2 * hidden``, the
    vision MLP width) allow a real-sized vision tower beside a small text tower.
    """
    from transformers import CLIPConfig

    return CLIPConfig(
        text_config={
            "vocab_size": vocab_size,
            "hidden_size": text_hidden,
            "intermediate_size": 2 * text_hidden,
            "num_hidden_layers": layers if text_layers is None else text_layers,
            "num_attention_heads": heads,
            "max_position_embeddings": 64,
            "eos_token_id": eos_token_id,
            "bos_token_id": bos_token_id,
            "pad_token_id": eos_token_id,
        },
        vision_config={
            "hidden_size": hidden,
            "intermediate_size": 2 * hidden if intermediate is None else intermediate,
            "num_hidden_layers": layers,
            "num_attention_heads": heads,
            "image_size": image_size,
            "patch_size": patch_size,
        },
        projection_dim=projection_dim,
    )


def write_clip_checkpoint(
    path: str | os.PathLike[str],
    seed: int = 0,
    merges: tuple[str, ...] = (),
    **config: Any,
) -> Path:
    """Save a seeded random ``CLIPModel`` and a tokenizer into the folder ``path``.

    Args:
        path: Output folder (created).
        seed: Seed of the random weights.
        merges: Extra BPE merges of the tokenizer.
        **config: Sizes passed to :func:`tiny_clip_config` (``hidden``, ``layers``, ...).

    Returns:
        ``path``.
    """
    import transformers
    from transformers import CLIPModel

    transformers.utils.logging.disable_progress_bar()
    path = Path(path)
    n = write_clip_tokenizer(path, merges)
    vocab = json.loads((path / "vocab.json").read_text())
    cfg = tiny_clip_config(n, vocab[END], vocab[START], **config)
    torch.manual_seed(int(seed))
    model = CLIPModel(cfg).eval()
    model.save_pretrained(str(path))
    return path


def set_text_embeddings(
    path: str | os.PathLike[str],
    phrases: list[str],
    targets: torch.Tensor,
    templates: tuple[str, ...] | list[str],
) -> float:
    """Rewrite a checkpoint's text projection so each phrase embeds to its target direction.

    Every prompt ``template.format(phrase)`` is run through the text tower; the projection
    ``W`` is the least-squares solution of ``pooled @ W^T = target`` over all prompts, exact
    while the number of prompts is at most the text tower's width. The phrase embedding of
    :class:`ffframework.frontends.clip.ClipTextEncoder` is then ``target / |target|``.

    Args:
        path: A checkpoint folder written by :func:`write_clip_checkpoint` (rewritten).
        phrases: The phrases.
        targets: ``(len(phrases), projection_dim)`` wanted directions.
        templates: The prompt templates the queries will use.

    Returns:
        The largest residual of the solve (about 1e-6 when exact).
    """
    import torch.nn.functional as F  # noqa: N812
    from transformers import CLIPModel, CLIPTokenizer

    model = CLIPModel.from_pretrained(str(path), local_files_only=True).eval()
    tok = CLIPTokenizer.from_pretrained(str(path), local_files_only=True)
    prompts = [t.format(p) for p in phrases for t in templates]
    ids = tok(prompts, padding=True, return_tensors="pt")
    with torch.no_grad():
        pooled = model.text_model(**ids).pooler_output.double()
    want = F.normalize(targets.double(), dim=1).repeat_interleave(len(templates), dim=0)
    sol = torch.linalg.lstsq(pooled, want).solution  # (width, d)
    residual = float((pooled @ sol - want).abs().max())
    with torch.no_grad():
        model.text_projection.weight.copy_(sol.T.float())
    model.save_pretrained(str(path))
    return residual


def vit_b16_timing_factory(tmp_path: str | os.PathLike[str]) -> dict[str, Any]:
    """A random checkpoint with CLIP ViT-B/16's vision tower, for timing (``ffusion bench``).

    Vision: 768 wide, 12 blocks of 12 heads, MLP 3072, patch 16, 224 px position grid,
    512-d projection (as ``openai/clip-vit-base-patch16``); the text tower is shrunk to
    one 96-wide block (it is not part of a frame's cost). Speed does not depend on the
    weight values.
    """
    path = Path(tmp_path) / "clip_vit_b16_random"
    if not (path / "config.json").is_file():
        write_clip_checkpoint(
            path,
            seed=0,
            hidden=768,
            layers=12,
            heads=12,
            patch_size=16,
            image_size=224,
            projection_dim=512,
            text_hidden=96,
            text_layers=1,
            intermediate=3072,
        )
    return {"weights": str(path)}


def smoke_factory(tmp_path: str | os.PathLike[str]) -> dict[str, Any]:
    """A tiny checkpoint folder; overrides that build ``frontend=clip`` from it.

    Raises:
        unittest.SkipTest: ``transformers`` is not installed (the option cannot build).
    """
    import importlib.util
    import unittest

    if importlib.util.find_spec("transformers") is None:
        raise unittest.SkipTest(
            "frontend=clip needs transformers (pip install 'ffframework[clip]')"
        )
    return {"weights": str(write_clip_checkpoint(Path(tmp_path) / "clip_tiny"))}
