"""Plugin specs of the built-in datasets options (no torch import)."""

from ffframework.datasets.configs import (
    OfficeAConfig,
    Open3DReconConfig,
    RealSenseConfig,
    ReplicaConfig,
    RosbagConfig,
    RSBagConfig,
    ScanNetConfig,
    SyntheticConfig,
    ThreeDMatchConfig,
    TUMConfig,
    TUMDeskConfig,
)
from ffframework.plugins.spec import PluginSpec

_FIX = "ffframework.datasets.fixtures"

SPECS: list[PluginSpec] = [
    PluginSpec(
        "dataset",
        "tum",
        TUMConfig,
        "TUM RGB-D (rgb.txt/depth.txt/groundtruth.txt, timestamp association, depth/5000, "
        "fr1/2/3 intrinsics)",
        smoke_factory=f"{_FIX}:smoke_tum",
    ),
    PluginSpec(
        "dataset",
        "tum_desk",
        TUMDeskConfig,
        "TUM fr1/xyz with dense desk labels ray-cast from a labelled TSDF mesh (generated "
        "into the cache at first use)",
        smoke_factory=f"{_FIX}:smoke_tum_desk",
    ),
    PluginSpec(
        "dataset",
        "threedmatch",
        ThreeDMatchConfig,
        "3DMatch / 7-Scenes / SUN3D layout (frame-XXXXXX.color/depth/pose, camera-intrinsics.txt)",
        smoke_factory=f"{_FIX}:smoke_threedmatch",
    ),
    PluginSpec(
        "dataset",
        "office_a",
        OfficeAConfig,
        "SUN3D office-a (3DMatch layout) with dense cubicle labels ray-cast from a labelled "
        "TSDF mesh (generated into the cache at first use)",
        smoke_factory=f"{_FIX}:smoke_office_a",
    ),
    PluginSpec(
        "dataset",
        "replica",
        ReplicaConfig,
        "Replica as rendered for iMAP/NICE-SLAM (results/frame*.jpg, depth*.png, traj.txt, "
        "depth/6553.5)",
        smoke_factory=f"{_FIX}:smoke_replica",
    ),
    PluginSpec(
        "dataset",
        "scannet",
        ScanNetConfig,
        "ScanNet export (color/, depth/, pose/, intrinsic/); colour resized to the depth camera",
        smoke_factory=f"{_FIX}:smoke_scannet",
    ),
    PluginSpec(
        "dataset",
        "open3d_recon",
        Open3DReconConfig,
        "Open3D reconstruction-system layout (image/, depth/, optional Redwood .log trajectory)",
        smoke_factory=f"{_FIX}:smoke_open3d_recon",
    ),
    PluginSpec(
        "dataset",
        "synthetic",
        SyntheticConfig,
        "procedural tabletop scene with class/instance/part ground truth (cached when path is "
        "null)",
        smoke_factory=f"{_FIX}:smoke_synthetic",
    ),
    PluginSpec(
        "dataset",
        "rosbag",
        RosbagConfig,
        "ROS 1 .bag / ROS 2 .db3/.mcap via rosbags (sensor_msgs Image + CameraInfo, stamp "
        "association, optional PoseStamped/TF ground truth)",
        smoke_factory="ffframework.datasets.bag_fixtures:smoke_rosbag",
    ),
    PluginSpec(
        "dataset",
        "rs_bag",
        RSBagConfig,
        "RealSense .bag recording replayed with open3d's RSBagReader or pyrealsense2 (depth "
        "aligned to colour)",
        smoke_factory="ffframework.datasets.realsense_fixtures:smoke_rs_bag",
    ),
    PluginSpec(
        "dataset",
        "realsense",
        RealSenseConfig,
        "live Intel RealSense camera (D400/L500), depth aligned to colour; runs in real time",
        smoke_factory="ffframework.datasets.realsense_fixtures:smoke_realsense",
        preflight="ffframework.datasets.realsense:preflight",
    ),
]
