"""The view readout's modes and defaults, stated once (no torch import).

:func:`ffframework.renderers.readout.readout_view` and
:func:`ffframework.labels.segment.classify_view` take their defaults from
:data:`READOUT_DEFAULTS`; the run schema's ``segmentation`` block
(:class:`ffframework.config.run.SegmentationConfig`) does too, so a library call and a
configured run read a view out the same way unless told otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

__all__ = ["READOUT_DEFAULTS", "ReadoutDefaults", "ReadoutMode"]


class ReadoutMode(StrEnum):
    """How a view is read out of the map."""

    #: Every pixel with the renderer's own ``n_coarse + n_fine`` samples (the paper's).
    full = "full"
    #: A few samples in a band around the measured depth, holes from a coarser grid.
    fast = "fast"


@dataclass(frozen=True)
class ReadoutDefaults:
    """Defaults of a view readout (their meaning: ``readout_view``).

    ``fast`` with one sample is the measured default (docs/results.md, "The readout":
    the same mIoU within noise as ``full``, 20-70x cheaper).
    """

    mode: ReadoutMode = ReadoutMode.fast
    band_samples: int = 1
    band: float | None = None
    hole_stride: int = 4


#: The one instance everyone reads.
READOUT_DEFAULTS = ReadoutDefaults()
