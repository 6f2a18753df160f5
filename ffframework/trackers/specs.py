"""Plugin specs of the built-in tracker options (no torch import).

The implementations are imported lazily: ``imap`` in :mod:`ffframework.trackers.imap`,
``rgbd_odometry`` and ``hybrid`` in :mod:`ffframework.trackers.odometry`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ffframework.plugins.spec import PluginSpec


@dataclass
class TrackerConfig:
    """Settings of the online system's *lost* state, shared by every tracker option.

    The lost state is the system's, not a tracker's (``ffframework.slam.system``): after
    ``lost_after`` consecutive tracking failures the system stops mapping and, each
    frame, tracks from the poses of the keyframes nearest the last good pose until the
    tracker accepts one. Tracker configs derive from this class; the tracker classes
    take the two keys as keyword arguments (and need not use them).

    Attributes:
        lost_after: Consecutive tracking failures after which the system is lost (>= 1).
        relocalise_keyframes: Keyframes (nearest the last good pose) tried per frame
            while lost, besides the last good pose itself; each is tracked against its
            own images by a frame-to-keyframe tracker, nearest first. -1 (the default):
            every keyframe; the nearest ones alone never find a camera that returns from
            a stretch of frames it tracked into the wrong place (docs/benchmarks.md).
    """

    lost_after: int = 3
    relocalise_keyframes: int = -1


@dataclass
class FrozenMapTrackerConfig(TrackerConfig):
    """Settings shared by the trackers that start from a prediction and read the map.

    Base of the ``imap``, ``rgbd_odometry`` and ``hybrid`` configs
    (:class:`ffframework.trackers.base.FrozenMapTracker`), so each default is stated once.

    Attributes:
        constant_velocity: Start from the constant-velocity prediction (else from the
            previous pose).
        min_valid_pixels: Fewer valid-depth pixels than this is a tracking failure.
        max_translation: A pose more than this many metres from the prediction is an
            implausible jump (tracking failure).
        max_rotation_deg: Same for rotation, degrees.
        n_coarse: Coarse samples per ray when the tracker renders the map (null: the
            renderer's own setting).
        n_fine: Same for fine samples.
    """

    constant_velocity: bool = True
    min_valid_pixels: int = 30
    max_translation: float = 0.3
    max_rotation_deg: float = 30.0
    n_coarse: int | None = None
    n_fine: int | None = None


@dataclass
class ImapTrackerConfig(FrozenMapTrackerConfig):
    """Config of :class:`ffframework.trackers.imap.ImapTracker`.

    The prediction, failure checks and sample counts are :class:`FrozenMapTrackerConfig`'s.

    Attributes:
        iterations: Adam iterations per frame.
        n_pixels: Pixels (with valid depth) sampled uniformly per frame.
        lr: Adam learning rate of the se(3) increment (metres / radians).
        max_loss_growth: Final loss above ``max_loss_growth x`` the initial loss is a
            blow-up (tracking failure).
        good_threshold: Normalised depth error below which a pixel counts as "good"
            for :attr:`TrackResult.good_fraction` (iMAP keyframe statistic, 0.1).
        lr_decay: The learning rate decays geometrically from ``lr`` to ``lr * lr_decay``
            over the iterations (Adam's steps stay about ``lr`` long, so a constant rate
            leaves the pose jittering by about ``lr``).
        min_good_fraction: A smaller share of pixels whose depth the map explains at the
            optimised pose (:attr:`TrackResult.good_fraction`) is a tracking failure: the
            frame does not fit the map (an unrelated view, a covered lens). 0 (default)
            switches the test off, as an under-trained map (few bootstrap iterations) scores
            low too; with a trained map well-tracked frames score 0.6-0.9 and unrelated views
            0.1-0.5, so 0.3-0.5 makes such frames failures (and the system lost).
    """

    _target_: str = "ffframework.trackers.imap.ImapTracker"
    iterations: int = 20
    n_pixels: int = 200
    lr: float = 0.01
    max_loss_growth: float = 4.0
    good_threshold: float = 0.1
    lr_decay: float = 0.1
    min_good_fraction: float = 0.0


@dataclass
class RgbdOdometryTrackerConfig(FrozenMapTrackerConfig):
    """Config of :class:`ffframework.trackers.odometry.RgbdOdometryTracker`.

    The prediction, the jump and valid-pixel checks and the sample counts of the model
    view are :class:`FrozenMapTrackerConfig`'s.

    Attributes:
        reference: ``keyframe`` (a keyframe's images at its mapper-optimised pose, chosen
            by ``keyframe``) or ``model`` (frame-to-model: a view of the neural map rendered at the
            constant-velocity prediction; every pixel of that view is a forward pass of
            the MLP, seconds per frame on a CPU, ``docs/benchmarks.md``).
        keyframe: Which keyframe: ``newest`` or ``nearest`` (the one whose pose is nearest
            the prediction: translation plus 0.3 m per radian; a camera back in a place it
            saw is tracked against the keyframes made there rather than the newest one).
        pyramid_iterations: Gauss-Newton iterations per pyramid level of Open3D's
            multi-scale odometry, coarsest level first; the length is the number of levels
            (levels narrower than 40 pixels are skipped).
        width: The odometry runs on images reduced by the integer factor nearest
            ``frame width / width`` (the map is rendered at that size; the cost of the
            model view grows with its pixels); 0 = full size.
        depth_max: Depth beyond this is ignored, metres (null: the run's ``far``).
        depth_diff: Largest depth difference of a correspondence, metres (Open3D's
            ``depth_outlier_trunc``; times the reduction factor, also the depth-edge test
            of the image reduction).
        depth_huber_delta: Huber threshold of the depth residual, metres.
        intensity_huber_delta: Huber threshold of the intensity residual (intensity in [0, 1]).
        min_fitness: A smaller share of inlier pixels is a tracking failure (lost).
        chunk: Rays per renderer call when rendering the model view.
        restart: When tracking from the constant-velocity prediction fails, track again
            from the previous pose before the frame counts as a failure.
        coarse_depth_diff: When > 0, a first solve on half-size images with this wider
            correspondence gate (metres), for steps of 10+ cm; 0 = off.
        multi_start: Track every frame from the prediction and from the previous pose and
            keep the result with more inlier pixels (twice the odometry's cost).
        method: Open3D's residual: ``hybrid`` (point-to-plane depth and intensity),
            ``point_to_plane`` (depth only) or ``intensity`` (colour only).
        refine: A second solve with this residual, started from the first one's pose
            (null: none).
    """

    _target_: str = "ffframework.trackers.odometry.RgbdOdometryTracker"
    reference: str = "keyframe"
    keyframe: str = "newest"
    pyramid_iterations: list[int] = field(default_factory=lambda: [10, 5, 3])
    width: int = 160
    depth_max: float | None = None
    depth_diff: float = 0.07
    depth_huber_delta: float = 0.05
    intensity_huber_delta: float = 0.1
    min_fitness: float = 0.05
    chunk: int = 8192
    restart: bool = False
    coarse_depth_diff: float = 0.0
    multi_start: bool = False
    method: str = "hybrid"
    refine: str | None = "point_to_plane"


@dataclass
class HybridTrackerConfig(ImapTrackerConfig):
    """Config of :class:`ffframework.trackers.odometry.HybridTracker`.

    The iMAP settings (inherited from the ``imap`` tracker) apply to the refinement,
    which starts from the odometry pose; ``odometry`` configures the first stage
    (``tracker.odometry.reference=keyframe`` etc.).

    Attributes:
        iterations: iMAP iterations after the odometry (a few).
        lr: Adam learning rate of the refinement (smaller than iMAP's: it starts close).
        odometry: The odometry stage.
    """

    _target_: str = "ffframework.trackers.odometry.HybridTracker"
    iterations: int = 5
    lr: float = 0.001
    odometry: RgbdOdometryTrackerConfig = field(default_factory=RgbdOdometryTrackerConfig)


SPECS: list[PluginSpec] = [
    PluginSpec(
        "tracker",
        "imap",
        ImapTrackerConfig,
        "iMAP tracking: Adam on an se(3) increment against the frozen map, with divergence checks",
        smoke_overrides={"iterations": 2, "n_pixels": 16},
    ),
    PluginSpec(
        "tracker",
        "rgbd_odometry",
        RgbdOdometryTrackerConfig,
        "Open3D multi-scale RGB-D odometry (hybrid, then point-to-plane refinement) against a "
        "rendered map view or keyframe",
        smoke_overrides={"pyramid_iterations": [2, 1], "width": 40},
    ),
    PluginSpec(
        "tracker",
        "hybrid",
        HybridTrackerConfig,
        "RGB-D odometry, then a few iMAP iterations against the map",
        smoke_overrides={"iterations": 1, "n_pixels": 16, "odometry.pyramid_iterations": [2, 1]},
    ),
]
