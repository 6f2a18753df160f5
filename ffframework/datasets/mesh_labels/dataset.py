"""What the readers of mesh-labelled sequences share: cached labels and instance ids."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from ffframework.datasets.base import FrameRecord, resolve_dir
from ffframework.datasets.mesh_labels.generate import (
    LabelledSequence,
    LabelSettings,
    ensure_labels,
)

INSTANCE_PATTERN = "frame-{id:06d}.instance.png"


class MeshLabelledMixin:
    """Frames that carry mesh-made labels and ``extras["instance"]`` (instance ids, 0 = none).

    The reader class sets :attr:`labelled` (what is labelled) and :attr:`label_defaults`
    (its generation settings; ``label_every`` and ``band`` come from the reader's own
    options); ``labels: null`` takes the labels from the cache, generated there at first use.
    """

    labelled: LabelledSequence
    label_defaults: LabelSettings = LabelSettings()
    name: str
    labels_dir: Path | None

    def cached_labels(self, path: str | None, label_every: int, band: int) -> str:
        """The cached labels folder of the sequence at ``path`` (generated first if absent).

        Raises:
            ValueError: ``label_every`` below 1 or ``band`` below 0.
        """
        if int(label_every) < 1 or int(band) < 0:
            raise ValueError(
                f"{self.name}: label_every must be >= 1 and band >= 0, got {label_every}, {band}"
            )
        settings = dataclasses.replace(
            self.label_defaults, label_every=int(label_every), band=int(band)
        )
        return str(ensure_labels(self.labelled, resolve_dir(path, self.name), settings))

    def load_extras(self, rec: FrameRecord, native_size: tuple[int, int]) -> dict[str, Any]:
        """``instance``: the frame's instance ids when it has a label image."""
        if self.labels_dir is None:
            return {}
        path = Path(self.labels_dir) / INSTANCE_PATTERN.format(id=rec.id)
        if not path.is_file():
            return {}
        return {"instance": self.read_index_image(path, native_size, "instance")}  # type: ignore[attr-defined]
