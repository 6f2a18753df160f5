"""Dataset ``office_a``: SUN3D office-a (3DMatch layout) with dense labels from a labelled mesh.

Frames as ``dataset=threedmatch`` reads them; every ``label_every``-th frame (by frame
id, 935-984) carries ``labels`` (class ids, 255 = ignore) and ``extras["instance"]``
(instance ids, 0 = none). With ``labels: null`` the labels come from the cache,
generated there at first use (:mod:`ffframework.datasets.mesh_labels.generate`). The
reference poses are the 3DMatch reconstruction's estimates (no motion capture).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ffframework.datasets.mesh_labels.dataset import MeshLabelledMixin
from ffframework.datasets.mesh_labels.generate import LabelledSequence, LabelSettings
from ffframework.datasets.threedmatch import ThreeDMatchDataset

#: The committed class file of the office cubicles.
CLASS_FILE = Path(__file__).with_name("classes.yaml")
#: What office-a's labels are made from and read with.
OFFICE_A = LabelledSequence(
    "office_a", CLASS_FILE, lambda path: ThreeDMatchDataset(path=path, invalid_depth=[65535])
)


class OfficeADataset(MeshLabelledMixin, ThreeDMatchDataset):
    """3DMatch-layout reader whose frames carry the ``office_a`` labels and instance ids.

    Args:
        labels: Labels folder, or None for the cached labels of ``path`` (generated
            first when absent).
        label_every: Every n-th frame is labelled (generation setting).
        band: Ignore band at class boundaries, pixels at 640x480 (generation setting).
        **common: The options of :class:`~ffframework.datasets.threedmatch.ThreeDMatchDataset`.
    """

    name = "office_a"
    labelled = OFFICE_A
    # the TSDF of every frame, to 5 m (the back wall is at 4 m) with an 8 cm truncation (at
    # 4 cm the far desk tops, seen at grazing angles, keep holes that show the panels below)
    label_defaults = LabelSettings(fuse_stride=1, depth_max=5.0, trunc=0.08)

    def __init__(
        self,
        path: str | None = None,
        labels: str | None = None,
        label_pattern: str = "frame-{id:06d}.label.png",
        label_every: int = 5,
        band: int = 3,
        **common: Any,
    ) -> None:
        if labels is None:
            labels = self.cached_labels(path, label_every, band)
        super().__init__(path=path, labels=labels, label_pattern=label_pattern, **common)
