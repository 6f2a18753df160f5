"""Structured configs of the dataset readers and the synthetic scene generator.

Plain dataclasses (no torch, no open3d) so that ``specs.py`` and Hydra's
ConfigStore can use them without importing the implementations.

Conventions shared by every reader (see :mod:`ffframework.datasets.base`):

* ``first_frame`` / ``last_frame`` are 0-based positions (``last_frame`` inclusive)
  in the sequence as found on disk, applied before ``stride``; ``max_frames``
  caps the result.
* ``intrinsics: [fx, fy, cx, cy]`` is given in the convention of calibration files
  (OpenCV: the top-left pixel centre is ``(0, 0)``); readers add 0.5 to ``cx, cy``
  to reach ffframework's pixel-centre convention (top-left centre ``(0.5, 0.5)``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: Object classes the synthetic generator knows (the table is always present).
SYNTHETIC_CLASSES: tuple[str, ...] = ("mug", "book", "bowl", "ball", "box", "keyboard")


@dataclass
class DatasetConfig:
    """Options common to every reader.

    Attributes:
        path: Dataset folder.
        max_frames: Keep at most this many frames (after selection), or all.
        stride: Keep every ``stride``-th frame.
        first_frame: First frame position used (0-based, before ``stride``).
        last_frame: Last frame position used (inclusive), or the end.
        depth_scale: Raw depth units per metre (``metres = raw / depth_scale``), used by the
            ``scale`` decoder.
        depth_decoder: ``scale`` (``raw / depth_scale``) or ``labelfusion``
            (``(raw >> 3) / 1e4``, LabelFusion's packed encoding).
        invalid_depth: Raw depth values that mean "no measurement" besides 0 (e.g. 65535).
        depth_trunc: Depths beyond this many metres become invalid (0); null keeps all.
        depth_min: Depths below this many metres become invalid (sensor minimum range).
        resize: ``[W, H]`` to resize every frame to (intrinsics scaled to match), or null.
        labels: Folder of per-frame label images, or null. A relative path is looked up
            in ``path`` first, then from the working directory (``.`` = the dataset folder).
        label_pattern: File name of a frame's label image in ``labels``; ``{id}`` is the
            frame's id in the dataset's own numbering (e.g. ``frame-{id:06d}.segm.png``
            for LabelFusion). ``classes.json`` (``{"id": "name"}``) next to them names classes.
        ignore_label: Label value that marks pixels not to score.
        fps: Frame rate used for timestamps when the dataset has none.
        intrinsics: ``[fx, fy, cx, cy]`` (calibration-file convention), overriding the
            dataset's own or the preset.
        camera: Name of an intrinsics preset (see ``ffframework.datasets.cameras.PRESETS``).
        on_bad_pose: ``error`` (default) or ``skip``: what to do with frames whose pose is
            missing a rigid transform (e.g. ScanNet's ``-inf`` poses when tracking was lost).
        on_bad_frame: ``skip`` (default) or ``error``: what a run does with a frame whose
            colour or depth image does not decode completely (truncated or corrupt file) or
            whose depth has no valid value. ``skip`` warns naming the file and counts the
            frame in ``metrics.json`` (``frames_skipped``); ``error`` stops the run.
    """

    _target_: str = ""
    path: str | None = None
    max_frames: int | None = None
    stride: int = 1
    first_frame: int = 0
    last_frame: int | None = None
    depth_scale: float = 1000.0
    depth_decoder: str = "scale"
    invalid_depth: list[int] = field(default_factory=list)
    depth_trunc: float | None = None
    depth_min: float = 0.0
    resize: list[int] | None = None
    labels: str | None = None
    label_pattern: str = "frame-{id:06d}.label.png"
    ignore_label: int = 255
    fps: float = 30.0
    intrinsics: list[float] | None = None
    camera: str | None = None
    on_bad_pose: str = "error"
    on_bad_frame: str = "skip"


@dataclass
class TUMConfig(DatasetConfig):
    """TUM RGB-D (``rgb.txt``, ``depth.txt``, ``groundtruth.txt``).

    Attributes:
        camera: ``auto`` picks ``tum_fr1/2/3`` from the folder name (``freiburg1`` ...).
        max_dt: Largest colour-depth timestamp difference (s) for a pair (TUM's 0.02).
        pose_max_dt: Largest frame-ground-truth timestamp difference (s).
        require_pose: Keep only frames with a ground-truth pose (as iMAP/NICE-SLAM do);
            false keeps every colour-depth pair (then ``pose_gt`` may be None).
    """

    _target_: str = "ffframework.datasets.tum.TUMDataset"
    depth_scale: float = 5000.0
    camera: str | None = "auto"
    max_dt: float = 0.02
    pose_max_dt: float = 0.02
    require_pose: bool = True


@dataclass
class TUMDeskConfig(TUMConfig):
    """TUM RGB-D freiburg1/xyz with the ``tum_desk`` dense labels (docs/results.md).

    Attributes:
        labels: Labels folder; null takes them from the cache (``$FFUSION_CACHE/labels``),
            generated there from the committed class file at first use (about a minute).
        label_every: Every n-th frame (TUM frame id) is labelled.
        band: Ignore band at class boundaries (pixels at 640x480).
    """

    _target_: str = "ffframework.datasets.tum_desk.dataset.TUMDeskDataset"
    label_pattern: str = "frame-{id:06d}.label.png"
    label_every: int = 20
    band: int = 3


@dataclass
class ThreeDMatchConfig(DatasetConfig):
    """3DMatch / 7-Scenes / SUN3D-style (``frame-XXXXXX.{color,depth,pose}``).

    Attributes:
        sequence: Sub-folder (e.g. ``seq-01``) when ``path`` holds several sequences.
    """

    _target_: str = "ffframework.datasets.threedmatch.ThreeDMatchDataset"
    invalid_depth: list[int] = field(default_factory=lambda: [65535])
    sequence: str | None = None


@dataclass
class OfficeAConfig(ThreeDMatchConfig):
    """SUN3D office-a with the ``office_a`` dense labels (docs/results.md).

    Attributes:
        labels: Labels folder; null takes them from the cache (``$FFUSION_CACHE/labels``),
            generated there from the committed class file at first use (about 20 s).
        label_every: Every n-th frame (by frame id) is labelled.
        band: Ignore band at class boundaries (pixels at 640x480).
    """

    _target_: str = "ffframework.datasets.office_a.dataset.OfficeADataset"
    label_pattern: str = "frame-{id:06d}.label.png"
    label_every: int = 5
    band: int = 3


@dataclass
class ReplicaConfig(DatasetConfig):
    """iMAP / NICE-SLAM Replica (``results/frame*.jpg``, ``results/depth*.png``, ``traj.txt``)."""

    _target_: str = "ffframework.datasets.replica.ReplicaDataset"
    depth_scale: float = 6553.5
    camera: str | None = "replica"


@dataclass
class ScanNetConfig(DatasetConfig):
    """ScanNet's exported layout (``color/``, ``depth/``, ``pose/``, ``intrinsic/``).

    Colour (1296x968) is resized to the depth resolution and the depth camera's
    intrinsics (``intrinsic/intrinsic_depth.txt``) are used, as NICE-SLAM does.
    """

    _target_: str = "ffframework.datasets.scannet.ScanNetDataset"


@dataclass
class Open3DReconConfig(DatasetConfig):
    """Open3D reconstruction-system layout (``image/``, ``depth/``, optional ``.log``).

    Attributes:
        camera: Preset used when no intrinsics file is found (PrimeSense default).
        trajectory: Redwood ``.log`` file (relative to ``path`` or absolute); null finds the
            only ``*.log`` in ``path`` if there is one.
        intrinsics_file: Open3D ``PinholeCameraIntrinsic`` JSON; null finds
            ``camera_intrinsic.json`` / ``intrinsic.json`` in ``path``.
    """

    _target_: str = "ffframework.datasets.open3d_recon.Open3DReconDataset"
    camera: str | None = "primesense"
    trajectory: str | None = None
    intrinsics_file: str | None = None


@dataclass
class GeneratorConfig:
    """Parameters of the procedural tabletop scene (see ``ffframework.datasets.synthetic``).

    Attributes:
        width: Image width in pixels.
        height: Image height in pixels.
        frames: Number of frames.
        trajectory: ``orbit`` (whole table in view from frame 0) or ``explore`` (starts at
            one end of the table and reveals objects unseen at frame 0).
        instances: Instances of each object class.
        classes: Object classes on the table (subset of ``mug, book, bowl, ball, box,
            keyboard``); the table itself is always class 0.
        seed: Seed of every random choice (layout, colours, trajectory jitter, sensor noise).
        depth_noise: Structured-light depth model (noise, quantisation, holes at edges,
            grazing angles and dark/shiny spots, limited range) for ``.depth.png``;
            ``.depth_gt.png`` always holds the exact depth.
        colour_noise: Standard deviation of the colour sensor noise (0 to 1 scale).
        lights: Number of point lights (1 or 2).
        supersample: Colour samples per pixel along each axis (anti-aliasing).
        hfov_deg: Horizontal field of view in degrees (Kinect-like 62.8 by default).
        orbit_degrees: Arc the ``orbit`` camera travels around the table.
        table_size: Table top ``[length, depth]`` in metres.
    """

    width: int = 320
    height: int = 240
    frames: int = 80
    trajectory: str = "orbit"
    instances: int = 3
    classes: list[str] = field(default_factory=lambda: list(SYNTHETIC_CLASSES))
    seed: int = 0
    depth_noise: bool = True
    colour_noise: float = 0.01
    lights: int = 2
    supersample: int = 2
    hfov_deg: float = 62.8
    orbit_degrees: float = 100.0
    table_size: list[float] = field(default_factory=lambda: [1.6, 0.9])


@dataclass
class SyntheticConfig(ThreeDMatchConfig):
    """A generated tabletop scene (the ``threedmatch`` layout plus ground-truth images).

    Attributes:
        path: A scene written by ``ffusion synth``; null generates (or reuses from the
            cache) the scene described by ``generator``.
        labels: Defaults to the scene folder itself (``frame-XXXXXX.label.png``).
        generator: Scene parameters used when ``path`` is null.
    """

    _target_: str = "ffframework.datasets.synthetic_dataset.SyntheticDataset"
    invalid_depth: list[int] = field(default_factory=list)
    generator: GeneratorConfig = field(default_factory=GeneratorConfig)


@dataclass
class RosbagConfig(DatasetConfig):
    """A ROS 1 ``.bag`` or ROS 2 (``.db3`` / ``.mcap``) recording, read with ``rosbags``.

    Attributes:
        path: ``.bag`` file, ROS 2 bag folder, or a ``.db3`` / ``.mcap`` file in one.
        rgb_topic: Colour ``sensor_msgs/Image`` topic (null: the bag's only non-depth one).
        depth_topic: Depth ``sensor_msgs/Image`` topic, registered to colour (null: the
            only one with ``depth`` in its name).
        info_topic: ``sensor_msgs/CameraInfo`` topic (null: the one beside ``rgb_topic``).
        pose_topic: Optional ground truth: ``geometry_msgs/PoseStamped``,
            ``geometry_msgs/TransformStamped`` or ``tf2_msgs/TFMessage`` (``/tf``).
        pose_frame: ``child_frame_id`` of the camera's optical frame on TF topics.
        world_frame: ``header.frame_id`` of those transforms (null: any).
        max_dt: Largest colour-depth stamp difference (s) for a pair.
        pose_max_dt: Largest frame-pose stamp difference (s).
        require_pose: With a pose topic, keep only frames that have a pose.
    """

    _target_: str = "ffframework.datasets.rosbag.RosbagDataset"
    rgb_topic: str | None = None
    depth_topic: str | None = None
    info_topic: str | None = None
    pose_topic: str | None = None
    pose_frame: str | None = None
    world_frame: str | None = None
    max_dt: float = 0.02
    pose_max_dt: float = 0.02
    require_pose: bool = True


@dataclass
class RSBagConfig:
    """A RealSense ``.bag`` recording (``realsense-viewer``, ``dataset=realsense record=...``).

    Attributes:
        path: The ``.bag`` file (``.db3`` with ``backend=pyrealsense2`` 2.57 or newer).
        backend: ``auto`` (``pyrealsense2`` when installed, else open3d's ``RSBagReader``,
            which skips frames it cannot pair), ``pyrealsense2`` or ``open3d``.
        max_frames: Keep at most this many frames.
        stride: Keep every ``stride``-th frame.
        first_frame: First frame position used (0-based).
        last_frame: Last frame position used (inclusive), or the end.
        depth_trunc: Depths beyond this many metres become invalid.
        depth_min: Depths below this many metres become invalid.
        resize: ``[W, H]`` output size (intrinsics scaled), or null.
        intrinsics: ``[fx, fy, cx, cy]`` override (calibration-file convention).
    """

    _target_: str = "ffframework.datasets.realsense.RSBagDataset"
    path: str | None = None
    backend: str = "auto"
    max_frames: int | None = None
    stride: int = 1
    first_frame: int = 0
    last_frame: int | None = None
    depth_trunc: float | None = None
    depth_min: float = 0.0
    resize: list[int] | None = None
    intrinsics: list[float] | None = None


@dataclass
class RealSenseConfig:
    """A live Intel RealSense camera (D400 / L500), depth aligned to colour.

    Attributes:
        serial: Serial number of the camera to open (null: the first one found).
        width: Stream width.
        height: Stream height.
        fps: Stream frame rate.
        backend: ``auto`` (``pyrealsense2`` when installed, else open3d's
            ``RealSenseSensor``), ``pyrealsense2`` or ``open3d``.
        record: Also record the stream to this ``.bag`` file, or null.
        max_frames: Stop after this many frames (null: until Ctrl-C).
        depth_trunc: Depths beyond this many metres become invalid.
        depth_min: Depths below this many metres become invalid.
        resize: ``[W, H]`` output size (intrinsics scaled), or null.
        timeout_s: Seconds to wait for a frame before failing.
    """

    _target_: str = "ffframework.datasets.realsense.RealSenseDataset"
    serial: str | None = None
    width: int = 640
    height: int = 480
    fps: int = 30
    backend: str = "auto"
    record: str | None = None
    max_frames: int | None = None
    depth_trunc: float | None = None
    depth_min: float = 0.0
    resize: list[int] | None = None
    timeout_s: float = 5.0
