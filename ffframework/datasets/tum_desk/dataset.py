"""Dataset ``tum_desk``: TUM RGB-D freiburg1/xyz with the dense labels made by :mod:`.generate`.

Frames as ``dataset=tum`` reads them; every ``label_every``-th frame (by TUM frame
id) carries ``labels`` (class ids, 255 = ignore) and ``extras["instance"]`` (instance
ids, 0 = none). With ``labels: null`` the labels come from the cache, generated
there at first use.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ffframework.datasets.base import FrameRecord
from ffframework.datasets.tum import TUMDataset

INSTANCE_PATTERN = "frame-{id:06d}.instance.png"


class TUMDeskDataset(TUMDataset):
    """TUM reader whose frames carry the ``tum_desk`` labels and instance ids.

    Args:
        labels: Labels folder, or None for the cached labels of ``path`` (generated
            first when absent).
        label_every: Every n-th frame is labelled (generation setting).
        band: Ignore band at class boundaries, pixels at 640x480 (generation setting).
        **common: The options of :class:`~ffframework.datasets.tum.TUMDataset`.
    """

    name = "tum_desk"

    def __init__(
        self,
        path: str | None = None,
        labels: str | None = None,
        label_pattern: str = "frame-{id:06d}.label.png",
        label_every: int = 20,
        band: int = 3,
        **common: Any,
    ) -> None:
        if labels is None:
            from ffframework.datasets.base import resolve_dir
            from ffframework.datasets.tum_desk.generate import LabelSettings, ensure_labels

            if int(label_every) < 1 or int(band) < 0:
                raise ValueError(
                    f"tum_desk: label_every must be >= 1 and band >= 0, got {label_every}, {band}"
                )
            root = resolve_dir(path, self.name)
            labels = str(
                ensure_labels(root, LabelSettings(label_every=int(label_every), band=int(band)))
            )
        super().__init__(path=path, labels=labels, label_pattern=label_pattern, **common)

    def load_extras(self, rec: FrameRecord, native_size: tuple[int, int]) -> dict[str, Any]:
        """``instance``: the frame's instance ids when it has a label image."""
        if self.labels_dir is None:
            return {}
        path = Path(self.labels_dir) / INSTANCE_PATTERN.format(id=rec.id)
        if not path.is_file():
            return {}
        return {"instance": self.read_index_image(path, native_size, "instance")}
