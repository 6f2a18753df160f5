"""Saving a running system's map and resuming a system from one.

:func:`system_payload` gathers everything a run needs to continue (weights,
keyframes, trajectory, clicks, the config without secrets, the records of lost and
skipped frames); :func:`save_system` writes it atomically in the map format
(:mod:`ffframework.mapfile.format`); :func:`resume_system` restores it into a system
built from a compatible config.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from ffframework.mapfile.format import (
    MapFormatError,
    components_payload,
    keyframes_from_payload,
    keyframes_payload,
    load_map,
    save_map,
    strip_secrets,
)
from ffframework.plugins.settings import plain
from ffframework.slam.system import OnlineSystem

__all__ = ["resume_system", "save_system", "system_payload"]


def system_payload(system: OnlineSystem) -> dict[str, Any]:
    """Everything needed to continue: weights, keyframes, trajectory, clicks, config."""
    idx, ts, poses = system.state.trajectory()
    cfg = plain(system.cfg)
    cfg = strip_secrets(cfg) if isinstance(cfg, Mapping) else {}
    cfg_yaml = OmegaConf.to_yaml(OmegaConf.create(cfg))
    components = components_payload(cfg, system.option_names)
    with system.state.map_lock:
        scene_sd = {k: v.detach().cpu().clone() for k, v in system.scene.state_dict().items()}
        renderer_sd = {k: v.detach().cpu().clone() for k, v in system.renderer.state_dict().items()}
    # taken before state.lock: add_click takes the click lock, then state.lock
    pending = system.pending_clicks()
    with system.state.lock:
        return {
            "config": cfg_yaml,
            "components": components,
            "scene": scene_sd,
            "renderer": renderer_sd,
            "feature_dim": int(system.renderer.feature_dim),
            "scene_feature_dim": int(system.renderer.scene_feature_dim),
            "num_classes": int(getattr(system.scene, "num_classes", 0)),
            "class_names": list(system.state.class_names),
            "clicks": [
                {"frame": c.frame, "u": c.u, "v": c.v, "class": c.cls} for c in system.state.clicks
            ],
            "keyframes": keyframes_payload(system.state),
            "trajectory": {
                "frames": idx,
                "timestamps": ts,
                "poses": poses,
                "good": [bool(system.state.good[i]) for i in idx],
            },
            "gt_poses": {int(k): v for k, v in system.gt_poses.items()},
            "next_frame": int(system.next_frame),
            "counters": dict(system.state.counters),
            "pending_clicks": [{"frame": f, "u": u, "v": v, "class": c} for f, u, v, c in pending],
            # so that a resumed run reports the same lost.txt and skipped frames
            "lost_reasons": {int(k): str(v) for k, v in system.lost_reasons.items()},
            "skipped_frames": [dict(s) for s in system.skipped_frames],
        }


def save_system(system: OnlineSystem, path: str | Path) -> Path:
    """Write the map atomically (:func:`ffframework.mapfile.format.save_map`)."""
    return save_map(path, system_payload(system))


def resume_system(system: OnlineSystem, path: str | Path) -> dict[str, Any]:
    """Restore a saved map into this system (built from a compatible config) to continue.

    Raises:
        MapFormatError: Incompatible file, or a map whose network does not fit this config.
    """
    data = load_map(path)
    if int(data["feature_dim"]) != int(system.renderer.feature_dim) or int(
        data["scene_feature_dim"]
    ) != int(system.renderer.scene_feature_dim):
        raise MapFormatError(
            f"{path}: the map decodes {data['feature_dim']}-dim features from a "
            f"{data['scene_feature_dim']}-dim latent, but this config gives "
            f"{system.renderer.feature_dim} and {system.renderer.scene_feature_dim}; "
            "resume with the "
            f"front-end and renderer settings the map was made with"
        )
    with system.state.map_lock:
        while getattr(system.scene, "num_classes", 0) < int(data["num_classes"]):
            system.scene.add_class()
        try:
            system.scene.load_state_dict(data["scene"])
            system.renderer.load_state_dict(data["renderer"])
        except RuntimeError as exc:
            raise MapFormatError(
                f"{path}: the saved network does not fit the configured one "
                "(scene/encoder/renderer "
                f"settings differ from those the map was made with): {exc}"
            ) from exc
        system.scene.to(system.device)
        system.renderer.to(system.device)
        system.state.map_version += 1
    st = system.state
    with st.lock:
        st.keyframes.clear()
        for kf in keyframes_from_payload(data["keyframes"], system.device):
            st.insert_keyframe(kf)
        traj = data["trajectory"]
        for i, t, p, g in zip(
            traj["frames"], traj["timestamps"], traj["poses"], traj["good"], strict=True
        ):
            st.set_pose(int(i), p, float(t), good=bool(g))
        st.class_names = list(data["class_names"])
        st.clicks = []
        for c in data["clicks"]:
            st.add_click(int(c["frame"]), float(c["u"]), float(c["v"]), str(c["class"]))
        st.counters.update({k: int(v) for k, v in data["counters"].items()})
    system.gt_poses.update({int(k): v for k, v in data.get("gt_poses", {}).items()})
    system.next_frame = int(data["next_frame"])
    system.lost_reasons = {int(k): str(v) for k, v in data.get("lost_reasons", {}).items()}
    system.skipped_frames = [dict(s) for s in data.get("skipped_frames", [])]
    system.set_pending_clicks(
        [
            (int(c["frame"]), float(c["u"]), float(c["v"]), str(c["class"]))
            for c in data.get("pending_clicks", [])
        ]
    )
    system.mapper.optimizer = None  # rebuilt on the next step
    return data
