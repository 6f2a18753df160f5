"""Segmentation's choices and defaults, stated once (no torch import).

:mod:`ffframework.labels.segment` (click anchors), :mod:`ffframework.eval.runner`
(holes, centring) and the run schema's ``segmentation`` block
(:class:`ffframework.config.run.SegmentationConfig`) take their defaults from
:data:`SEGMENT_DEFAULTS`; the readout's own (mode, samples, band, hole grid) are
:data:`ffframework.renderers.readout_config.READOUT_DEFAULTS`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

__all__ = ["SEGMENT_DEFAULTS", "AnchorSource", "HoleReadout", "SegmentDefaults"]


class AnchorSource(StrEnum):
    """Where a click's feature anchor comes from (``render_clicks``)."""

    #: The map's decoded features along the click ray.
    rendered = "rendered"
    #: The front-end's own features of the clicked keyframe at the click.
    features = "features"
    #: Rendered where the click has measured depth, the front-end's where it has none.
    auto = "auto"


class HoleReadout(StrEnum):
    """How the pixels of a scored view without measured depth are labelled."""

    #: Read out of the map like every other pixel.
    map = "map"
    #: The front-end's own features of the view, nearest click by cosine.
    front_end = "front_end"


@dataclass(frozen=True)
class SegmentDefaults:
    """Defaults of segmenting a view with clicks (their meaning: ``SegmentationConfig``)."""

    anchors: AnchorSource = AnchorSource.rendered
    holes: HoleReadout = HoleReadout.front_end


#: The one instance everyone reads.
SEGMENT_DEFAULTS = SegmentDefaults()
