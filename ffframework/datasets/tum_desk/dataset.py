"""Dataset ``tum_desk``: TUM RGB-D freiburg1/xyz with dense labels made from a labelled mesh.

Frames as ``dataset=tum`` reads them; every ``label_every``-th frame (by TUM frame
id) carries ``labels`` (class ids, 255 = ignore) and ``extras["instance"]`` (instance
ids, 0 = none). With ``labels: null`` the labels come from the cache, generated
there at first use (:mod:`ffframework.datasets.mesh_labels.generate`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ffframework.datasets.mesh_labels.dataset import MeshLabelledMixin
from ffframework.datasets.mesh_labels.generate import LabelledSequence, LabelSettings
from ffframework.datasets.tum import TUMDataset

#: The committed class file of the fr1/xyz desk.
CLASS_FILE = Path(__file__).with_name("classes.yaml")
#: What fr1/xyz's labels are made from and read with.
TUM_DESK = LabelledSequence("tum_desk", CLASS_FILE, lambda path: TUMDataset(path=path))


class TUMDeskDataset(MeshLabelledMixin, TUMDataset):
    """TUM reader whose frames carry the ``tum_desk`` labels and instance ids.

    Args:
        labels: Labels folder, or None for the cached labels of ``path`` (generated
            first when absent).
        label_every: Every n-th frame is labelled (generation setting).
        band: Ignore band at class boundaries, pixels at 640x480 (generation setting).
        **common: The options of :class:`~ffframework.datasets.tum.TUMDataset`.
    """

    name = "tum_desk"
    labelled = TUM_DESK
    # the TSDF of every 2nd frame
    label_defaults = LabelSettings(fuse_stride=2)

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
            labels = self.cached_labels(path, label_every, band)
        super().__init__(path=path, labels=labels, label_pattern=label_pattern, **common)
