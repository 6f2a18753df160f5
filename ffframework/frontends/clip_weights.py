"""Checks of a CLIP checkpoint folder and of ``transformers``, importing neither torch nor it.

Used by ``frontend=clip`` itself and by its preflight, which runs before a command writes
anything, so that a missing ``frontend.weights`` or a missing ``transformers`` is one line.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Sequence
from pathlib import Path

#: Files a Hugging Face ``CLIPModel`` folder may hold its weights in.
WEIGHT_FILES = ("model.safetensors", "pytorch_model.bin")
INSTALL_HINT = "pip install 'ffframework[clip]' (transformers; CPU torch, no torchvision)"


def check_transformers(what: str = "frontend=clip") -> None:
    """Raise one clear line unless ``transformers`` can be imported.

    Raises:
        ImportError: It is not installed.
    """
    if importlib.util.find_spec("transformers") is None:
        raise ImportError(f"{what} needs the 'transformers' package: {INSTALL_HINT}")


def check_checkpoint_dir(weights: str | os.PathLike[str] | None, option: str) -> Path:
    """The checkpoint folder, or one clear error naming ``option`` and what is missing.

    Raises:
        ValueError: ``weights`` is not given.
        FileNotFoundError: The folder, its ``config.json`` or its weight file is missing.
    """
    if weights is None or str(weights).strip() in ("", "null", "None"):
        raise ValueError(
            f"{option} is not set: CLIP weights cannot be downloaded here; give a Hugging Face "
            f"CLIPModel folder, e.g. {option}=/path/to/clip-vit-base-patch16 "
            "(docs/frontends.md says how to get one)"
        )
    path = Path(str(weights)).expanduser()
    if not path.is_dir():
        raise FileNotFoundError(f"{option}={str(path)!r}: no such folder")
    if not (path / "config.json").is_file():
        raise FileNotFoundError(
            f"{option}={str(path)!r} has no config.json (expected a Hugging Face CLIPModel folder)"
        )
    if not any((path / f).is_file() for f in WEIGHT_FILES):
        raise FileNotFoundError(
            f"{option}={str(path)!r} has no weights ({' or '.join(WEIGHT_FILES)})"
        )
    return path


def preflight(overrides: Sequence[str]) -> None:
    """Before a command with ``frontend=clip`` writes anything: transformers and the folder.

    Args:
        overrides: The command line's overrides (``frontend.weights=...`` is read from them).

    Raises:
        ImportError: ``transformers`` is missing.
        ValueError / FileNotFoundError: ``frontend.weights`` is missing or not a checkpoint.
    """
    check_transformers()
    opts = dict(o.lstrip("+~").split("=", 1) for o in overrides if "=" in o)
    check_checkpoint_dir(opts.get("frontend.weights"), "frontend.weights")
