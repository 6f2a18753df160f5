"""A saved map opened for export and offline labelling (no front-end, no SLAM loop).

The file format is :mod:`ffframework.mapfile.format`'s. The scene network and
renderer are rebuilt as the online system builds them
(``renderer(feature_dim=k, latent_dim=h)``, ``encoder``,
``scene(encoder, feature_dim=renderer.scene_feature_dim)``) with ``k`` taken from
the file, so the (possibly heavy) feature front-end is never loaded.

A map file is data, never code: each component is resolved by its group and the
*registered option name* stored in the map
(:func:`ffframework.plugins.registry.build_from_data`), its stored settings are
checked against that option's structured config (unknown keys and wrong types are
refused) and the implementation is the registry's, never a ``_target_`` read from the
file. Maps of format version 1 (which stored only ``_target_``) open when that
``_target_`` is the implementation of a registered option. Anything else is a
one-line :class:`~ffframework.mapfile.format.MapFormatError`.
"""

from __future__ import annotations

import copy
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from ffframework.assembly import build_map, latent_dim_of
from ffframework.interfaces import Intrinsics, Renderer, SceneNetwork
from ffframework.plugins.settings import config_value
from ffframework.slam.system_config import SYSTEM_DEFAULTS


@dataclass
class MapKeyframe:
    """What export and labelling need of a keyframe.

    Attributes:
        frame_index: Dataset frame index.
        intrinsics: Camera intrinsics.
        pose: ``(4, 4)`` float32 camera-to-world (mapper-optimised).
        rgb: ``(H, W, 3)`` uint8 colour.
        depth: ``(H, W)`` float32 metres (0 = invalid).
    """

    frame_index: int
    intrinsics: Intrinsics
    pose: Tensor
    rgb: Tensor
    depth: Tensor


@dataclass
class SavedMap:
    """A loaded map: modules in eval mode, keyframes, trajectory, classes and clicks.

    Attributes:
        path: The file it came from.
        data: The raw payload (kept so an updated map can be written back).
        cfg: The resolved config of the run that made it.
        scene: The scene network.
        renderer: The renderer.
        near: Near bound of rendering, metres.
        far: Far bound, metres.
        keyframes: Keyframes in id order.
        poses: ``{frame index: (4, 4)}`` every tracked frame's pose (keyframes optimised).
        class_names: Class names in class-id order.
        clicks: ``[{frame, u, v, class}]`` clicks of the map.
    """

    path: Path
    data: dict[str, Any]
    cfg: Any
    scene: SceneNetwork
    renderer: Renderer
    near: float
    far: float
    keyframes: list[MapKeyframe]
    poses: dict[int, Tensor]
    class_names: list[str] = field(default_factory=list)
    clicks: list[dict[str, Any]] = field(default_factory=list)

    @property
    def intrinsics(self) -> Intrinsics:
        """Intrinsics of the first keyframe (the camera of the sequence)."""
        if not self.keyframes:
            raise ValueError(f"{self.path}: the map has no keyframes")
        return self.keyframes[0].intrinsics

    def keyframe_of(self, frame_index: int) -> MapKeyframe | None:
        """The keyframe made from ``frame_index``, or None."""
        for kf in self.keyframes:
            if kf.frame_index == frame_index:
                return kf
        return None

    def pose_of(self, frame_index: int) -> Tensor:
        """``(4, 4)`` pose of a tracked frame (a keyframe's optimised pose when it is one).

        Raises:
            KeyError: The map has no pose for that frame.
        """
        kf = self.keyframe_of(frame_index)
        if kf is not None:
            return kf.pose
        if frame_index not in self.poses:
            known = sorted(self.poses)
            span = f"{known[0]}..{known[-1]}" if known else "none"
            raise KeyError(
                f"{self.path}: no pose for frame {frame_index}; the map tracked frames {span} "
                f"(keyframes {[k.frame_index for k in self.keyframes]})"
            )
        return self.poses[frame_index]

    def bounds(self, margin: float = 0.05, stride: int = 8, percentile: float = 0.5) -> np.ndarray:
        """``(2, 3)`` world box of the keyframes' back-projected depth, grown by ``margin`` m."""
        pts = []
        for kf in self.keyframes:
            d = kf.depth.numpy()[stride // 2 :: stride, stride // 2 :: stride]
            rows, cols = np.nonzero((d > self.near) & (d < self.far))
            if len(rows) == 0:
                continue
            z = d[rows, cols].astype(np.float64)
            u = cols * stride + stride // 2 + 0.5
            v = rows * stride + stride // 2 + 0.5
            K = kf.intrinsics
            pc = np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z], axis=1)
            T = kf.pose.numpy().astype(np.float64)
            pts.append(pc @ T[:3, :3].T + T[:3, 3])
        if not pts:
            raise ValueError(
                f"{self.path}: no valid keyframe depth to bound the map; give the box explicitly "
                "(mesh.bounds=[[xmin,ymin,zmin],[xmax,ymax,zmax]])"
            )
        allp = np.concatenate(pts)
        lo = np.percentile(allp, percentile, axis=0) - margin
        hi = np.percentile(allp, 100 - percentile, axis=0) + margin
        return np.stack([lo, hi])

    def keyframe_views(self) -> list[tuple[np.ndarray, Intrinsics, np.ndarray, np.ndarray]]:
        """``(pose, intrinsics, rgb uint8, depth)`` of each keyframe, as numpy."""
        return [
            (kf.pose.numpy().astype(np.float64), kf.intrinsics, kf.rgb.numpy(), kf.depth.numpy())
            for kf in self.keyframes
        ]

    def updated_payload(self) -> dict[str, Any]:
        """The payload with this object's network weights, classes and clicks (for saving)."""
        data = copy.copy(self.data)
        for key in ("format", "format_version", "versions", "created"):
            data.pop(key, None)
        data["scene"] = {k: v.detach().cpu().clone() for k, v in self.scene.state_dict().items()}
        data["renderer"] = {
            k: v.detach().cpu().clone() for k, v in self.renderer.state_dict().items()
        }
        data["num_classes"] = int(getattr(self.scene, "num_classes", 0))
        data["class_names"] = list(self.class_names)
        data["clicks"] = [dict(c) for c in self.clicks]
        comps = dict(data.get("components") or {})
        for group in MAP_GROUPS:
            name, settings = resolve_component(group, self.cfg[group])
            comps[group] = {"option": name, "config": settings}
        data["components"] = comps
        return data


#: Components a saved map rebuilds, in build order.
MAP_GROUPS = ("renderer", "encoder", "scene")

#: Settings older maps record that the options no longer have, with the one value that
#: behaves as the options do now: a map saved at that value loads, any other is refused.
REMOVED_SETTINGS: dict[str, dict[str, Any]] = {
    "renderer": {
        "decoder_hidden": 0,
        "decoder_skip": False,
        "feature_gradient": "shared",
        "last_delta": "inf",
    },
    "scene": {"latent_head": "auto", "density_activation": "relu"},
}


def drop_removed_settings(group: str, settings: dict[str, Any]) -> dict[str, Any]:
    """``settings`` without the removed ones (:data:`REMOVED_SETTINGS`) at their old default.

    Raises:
        ValueError: The map was saved with a removed setting at another value (it would
            not load as it was trained).
    """
    out = dict(settings)
    for key, default in REMOVED_SETTINGS.get(group, {}).items():
        if key not in out:
            continue
        value = out.pop(key)
        if value != default:
            raise ValueError(
                f"the map was saved with {group}.{key}={value!r}, an option this version no "
                f"longer has (only {default!r} loads); load it with the version that wrote it"
            )
    return out


def resolve_component(group: str, node: Any) -> tuple[str, dict[str, Any]]:
    """``(option name, settings)`` of one component of a map config, checked.

    ``node`` is ``{"option": name, "config": {...}}`` (format 2), or the settings
    themselves with a ``_target_`` (format 1, or a run config), which must be the
    implementation of a registered option of ``group``.

    Raises:
        ValueError: No registered option fits (the message names the problem).
    """
    from omegaconf import DictConfig, ListConfig, OmegaConf

    from ffframework.plugins import registry

    if isinstance(node, DictConfig | ListConfig):
        node = OmegaConf.to_container(node, resolve=False)
    if not isinstance(node, dict):
        raise ValueError(f"the map's {group} entry is a {type(node).__name__}, not a mapping")
    if "option" in node and "config" in node and set(node) <= {"option", "config"}:
        name, settings = node["option"], node["config"]
        if not isinstance(name, str):
            raise ValueError(f"the map records no registered {group} option (option={name!r})")
        if not isinstance(settings, dict):
            raise ValueError(f"the map's {group} settings are not a mapping")
        registry.get(group, name)  # UnknownPluginError lists the available names
        return name, dict(settings)
    target = node.get("_target_")
    if not isinstance(target, str):
        raise ValueError(f"the map's {group} entry names no option")
    names = registry.options_with_target(group, target)
    if not names:
        raise ValueError(
            f"the map's {group} names the implementation {target!r}, which is no registered "
            f"{group} option ({', '.join(registry.available(group))}); refusing to run it"
        )
    for name in names:
        try:
            registry.check_config_fields(registry.get(group, name).spec.config, node, group)
        except registry.PluginConfigError:
            continue
        return name, dict(node)
    return names[0], dict(node)  # build_from_data reports why the settings do not fit


def build_modules(
    cfg: Any, feature_dim: int, scene_feature_dim: int
) -> tuple[SceneNetwork, Renderer]:
    """Build scene and renderer as the online system does, with ``k`` given.

    Every component is a registered option (:func:`resolve_component`), built with the
    registry's implementation and the map's checked settings
    (:func:`ffframework.plugins.registry.build_from_data`).

    Args:
        cfg: A map's config (:attr:`SavedMap.cfg`, or a run config): ``renderer``,
            ``encoder`` and ``scene`` entries, ``latent_dim`` optionally.
        feature_dim: ``k``, the rendered feature dimension.
        scene_feature_dim: The feature dimension the scene network outputs.

    Raises:
        ValueError: A missing or unregistered component, or settings that do not fit.
    """
    from ffframework.plugins import registry

    for group in MAP_GROUPS:
        if config_value(cfg, group) is None:
            raise ValueError(
                f"the map's config has no {group!r} section; it was not written by `ffusion run`"
            )
    parts = {}
    for group in MAP_GROUPS:
        name, settings = resolve_component(group, cfg[group])
        parts[group] = (name, drop_removed_settings(group, settings))
    for group, (name, settings) in parts.items():  # all settings first, then derived values
        registry.check_config_fields(registry.get(group, name).spec.config, settings, group)
    try:  # h as the system derived it: latent_dim, else the scene's hidden_dim
        latent_dim = latent_dim_of(
            {"latent_dim": config_value(cfg, "latent_dim"), "scene": parts["scene"][1]}
        )
    except ValueError as exc:
        raise ValueError(f"the map's {exc}") from None

    def from_data(group: str, part: tuple[str, dict[str, Any]], kwargs: dict[str, Any]) -> Any:
        if group == "scene" and int(kwargs["feature_dim"]) != int(scene_feature_dim):
            raise ValueError(
                f"the map's renderer wants a {kwargs['feature_dim']}-dim scene feature but the "
                f"map stores {scene_feature_dim}; the config inside the map is inconsistent"
            )
        return registry.build_from_data(group, part[0], part[1], **kwargs)

    modules = build_map(parts, int(feature_dim), latent_dim=int(latent_dim), builder=from_data)
    scene, renderer = modules.scene, modules.renderer
    return scene, renderer


def _map_config(data: dict[str, Any]) -> Any:
    """The map's config for :func:`build_modules`: components, ``latent_dim``, ``near``, ``far``.

    Format 2 maps give their components (option names and settings); format 1 maps only
    their config text, whose ``renderer``/``encoder``/``scene`` sections carry a
    ``_target_``. The text is parsed as plain YAML data (``yaml.safe_load``); only the
    component sections and the scalar settings are kept.
    """
    import yaml
    from omegaconf import OmegaConf

    text = data.get("config")
    run: Any = {}
    if isinstance(text, str):
        try:
            run = yaml.safe_load(text) or {}
        except yaml.YAMLError as exc:
            raise ValueError(f"the map's config text is not YAML ({type(exc).__name__})") from exc
    elif isinstance(text, dict):
        run = text
    if not isinstance(run, dict):
        run = {}
    comps = data.get("components")
    out: dict[str, Any] = {}
    for group in MAP_GROUPS:
        if isinstance(comps, dict):
            if group not in comps:
                raise ValueError(f"the map records no {group} component")
            out[group] = comps[group]
        elif group in run:
            out[group] = run[group]
    for key, default in (("near", 0.1), ("far", 6.0), ("latent_dim", None)):
        value = run.get(key, default)
        if value is not None and (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise ValueError(f"the map's {key} must be a number, got {value!r:.40}")
        out[key] = value
    if not 0 <= out["near"] < out["far"]:
        raise ValueError(f"the map's near/far bounds {out['near']}/{out['far']} are invalid")
    return OmegaConf.create(out)


def load_saved_map(path: str | os.PathLike[str], device: str | torch.device = "cpu") -> SavedMap:
    """Open a map written by ``ffusion run`` (:func:`ffframework.mapfile.format.save_map`).

    Nothing named by the file runs: the components are registered options
    (:func:`build_modules`), and the file's checksum, fields and tensors are checked
    (:func:`ffframework.mapfile.format.load_map`).

    Raises:
        FileNotFoundError: No such file.
        ffframework.mapfile.format.MapFormatError: Not a map, an incompatible version,
            a corrupt or crafted file, an unregistered component, settings that do not fit
            the option, or weights that do not fit the config stored with them.
    """
    from ffframework.mapfile.format import MapFormatError, load_map

    path = Path(path).expanduser()
    data = load_map(path)
    try:
        cfg = _map_config(data)
        scene, renderer = build_modules(
            cfg, int(data["feature_dim"]), int(data["scene_feature_dim"])
        )
        while int(getattr(scene, "num_classes", 0)) < int(data["num_classes"]):
            scene.add_class()
        scene.load_state_dict(data["scene"])
        renderer.load_state_dict(data["renderer"])
    except Exception as exc:  # noqa: BLE001 - whatever a bad map makes a constructor raise
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise MapFormatError(
            f"{path}: cannot rebuild the map's networks: {type(exc).__name__}: {first}"
        ) from exc
    scene.to(device).eval()
    renderer.to(device).eval()
    for p in [*scene.parameters(), *renderer.parameters()]:
        p.requires_grad_(False)
    kfs = []
    for d in data.get("keyframes", []):
        fx, fy, cx, cy, w, h = d["intrinsics"]
        kfs.append(
            MapKeyframe(
                frame_index=int(d["frame_index"]),
                intrinsics=Intrinsics(float(fx), float(fy), float(cx), float(cy), int(w), int(h)),
                pose=d["pose"].detach().to(torch.float32).cpu(),
                rgb=d["rgb"].cpu(),
                depth=d["depth"].to(torch.float32).cpu(),
            )
        )
    traj = data.get("trajectory", {})
    poses = {
        int(i): p.detach().to(torch.float32).cpu()
        for i, p in zip(traj.get("frames", []), traj.get("poses", []), strict=True)
    }
    return SavedMap(
        path=path,
        data=data,
        cfg=cfg,
        scene=scene,
        renderer=renderer,
        near=float(config_value(cfg, "near", SYSTEM_DEFAULTS.near)),
        far=float(config_value(cfg, "far", SYSTEM_DEFAULTS.far)),
        keyframes=kfs,
        poses=poses,
        class_names=[str(n) for n in data.get("class_names", [])],
        clicks=[dict(c) for c in data.get("clicks", [])],
    )
