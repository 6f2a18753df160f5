"""Light plugin specs: what an entry point exports. Imports no torch.

A plugin (built-in or third-party) exports a :class:`PluginSpec` (or a list of
them) through an entry point in group ``ffframework.<group>``. The spec names
the option, points at its structured config dataclass (which carries the
``_target_`` of the implementation) and gives a one-line description. The
implementation module is only imported when the option is built.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class PluginSpec:
    """One option of one config group.

    Attributes:
        group: Config group, one of :data:`GROUPS` (e.g. ``"frontend"``).
        name: Option name, as selected on the command line (``frontend=NAME``).
        config: Structured-config dataclass; must have a ``_target_`` field
            naming the implementation class as ``"package.module.Class"``.
        description: One line shown by ``ffusion list``.
        smoke_overrides: Config overrides giving a tiny, fast instance; used by
            the test that builds every option on CPU.
        smoke_factory: Optional ``"module:function"``; called with a temporary
            directory, it returns extra overrides (e.g. writes a tiny dataset
            and returns ``{"path": ...}``). Imported only by that test.
        preflight: Optional ``"module:function"`` called with the command line's
            overrides before a Hydra command writes anything, when the option is
            selected there; it raises with a one-line message when the option cannot
            run (e.g. no camera connected).
    """

    group: str
    name: str
    config: type
    description: str
    smoke_overrides: Mapping[str, Any] = field(default_factory=dict)
    smoke_factory: str | None = None
    preflight: str | None = None

    def __post_init__(self) -> None:
        if self.group not in GROUPS:
            raise ValueError(
                f"plugin {self.name!r}: unknown group {self.group!r}; groups are {sorted(GROUPS)}"
            )
        if not self.name or not self.name.replace("_", "").replace("-", "").isalnum():
            raise ValueError(f"plugin name {self.name!r} must be a non-empty identifier")
        if not dataclasses.is_dataclass(self.config):
            raise TypeError(f"plugin {self.group}/{self.name}: config must be a dataclass type")
        target = getattr(self.config, "_target_", None)
        if not isinstance(target, str) or "." not in target:
            raise TypeError(
                f"plugin {self.group}/{self.name}: config {self.config.__name__} needs a "
                "string field `_target_` naming the implementation class"
            )

    @property
    def target(self) -> str:
        """Dotted path of the implementation class."""
        return self.config._target_  # type: ignore[attr-defined]


@dataclass(frozen=True)
class GroupSpec:
    """A config group and the contract its options implement.

    Attributes:
        name: Group name.
        base: ``"module:Class"`` every built object must be an instance of.
        description: What the group is for.
        runtime_kwargs: ``"module:function"`` returning the keyword arguments the
            system passes at build time (e.g. the encoder for a scene network),
            in a tiny CPU form; used by the smoke test of every option.
    """

    name: str
    base: str
    description: str
    runtime_kwargs: str | None = None


GROUPS: dict[str, GroupSpec] = {
    g.name: g
    for g in (
        GroupSpec("dataset", "ffframework.interfaces:RGBDDataset", "RGB-D frame sources"),
        GroupSpec(
            "frontend",
            "ffframework.interfaces:FrontEnd",
            "frozen 2D feature extractors",
        ),
        GroupSpec("encoder", "ffframework.interfaces:Encoder", "positional encodings of 3D points"),
        GroupSpec(
            "scene",
            "ffframework.interfaces:SceneNetwork",
            "scene networks (the map)",
            "ffframework.assembly:scene_kwargs",
        ),
        GroupSpec(
            "renderer",
            "ffframework.interfaces:Renderer",
            "volumetric renderers",
            "ffframework.assembly:renderer_kwargs",
        ),
        GroupSpec("tracker", "ffframework.interfaces:Tracker", "camera trackers"),
        GroupSpec("keyframe", "ffframework.interfaces:KeyframePolicy", "keyframe policies"),
        GroupSpec(
            "label_head",
            "ffframework.interfaces:LabelHead",
            "class predictors from clicks",
            "ffframework.assembly:label_head_kwargs",
        ),
        GroupSpec("viz", "ffframework.interfaces:Visualizer", "visualisation back-ends"),
    )
}
