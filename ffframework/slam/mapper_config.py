"""The mapper's settings (the ``mapper:`` block of the run config), without torch.

:class:`MapperConfig` is both the schema of ``mapper.*`` in ``conf/run.yaml`` (through
:class:`ffframework.config.run.RunConfig`) and what :class:`ffframework.slam.mapper.Mapper`
is built with, so its defaults are the ones a run uses. It lives apart from the mapper
so that composing a config does not import torch.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["MapperConfig"]


@dataclass
class MapperConfig:
    """Mapping settings (the ``mapper:`` block of ``conf/run.yaml``).

    The defaults are sized for a 2-core CPU run (docs/slam.md).

    Attributes:
        iterations: Steps per mapping round (per frame in lockstep mode).
        bootstrap_iterations: Steps on the first frame alone before tracking starts.
        rays_per_frame: Depth rays drawn per window frame (full resolution, active sampling).
        feature_rays_per_frame: Feature-map cells supervised per window frame (at the
            cell centres, each target a cell's own feature: the paper's supervision at
            feature-map resolution).
        window: Frames per step: the current frame plus ``window - 1`` keyframes (iMAP:
            3 by loss + the newest + the current frame).
        lr: Adam learning rate of the network and renderer parameters; higher than
            iMAP's because a CPU affords few steps per frame.
        pose_lr: Adam learning rate of the keyframe pose increments (0 freezes them).
        depth_weight: Weight of the geometric loss.
        feature_weight: Weight of the L2 feature loss
            (:func:`ffframework.renderers.losses.feature_loss`, a per-channel mean): x10 fits
            ``G`` in the few hundred steps a CPU run has (docs/results.md).
        semantic_weight: Weight of the semantic cross-entropy at clicks.
        colour_weight: Weight of the photometric loss (only when the scene renders colour).
        grid: ``[Gy, Gx]`` regions of image active sampling.
        uniform_fraction: Share of samples drawn uniformly regardless of region losses.
        backup_every: Steps between copies of the parameters used to undo a corrupting step.
        final_iterations: Steps once the sequence has ended
            (:meth:`ffframework.slam.system.OnlineSystem.finish`), each on ``window``
            keyframes drawn uniformly from all of them: the online windows always hold the
            current frame and the newest keyframe, so the map leans to the last views.
        final_share: More final-pass steps, as a share of the online rounds' steps
            (``mapping_rounds x iterations``), so the pass scales with the run: a run of few
            keyframes gets few steps and is not fitted to those views alone.
    """

    iterations: int = 3
    bootstrap_iterations: int = 100
    rays_per_frame: int = 200
    feature_rays_per_frame: int = 100
    window: int = 5
    lr: float = 0.005
    pose_lr: float = 0.001
    depth_weight: float = 1.0
    feature_weight: float = 10.0
    semantic_weight: float = 1.0
    colour_weight: float = 1.0
    grid: list[int] = field(default_factory=lambda: [8, 8])
    uniform_fraction: float = 0.2
    backup_every: int = 10
    final_iterations: int = 0
    final_share: float = 0.0

    def __post_init__(self) -> None:
        for name in (
            "iterations",
            "bootstrap_iterations",
            "rays_per_frame",
            "feature_rays_per_frame",
            "final_iterations",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"mapper.{name} must be >= 0, got {getattr(self, name)}")
        if self.window < 1:
            raise ValueError(f"mapper.window must be >= 1, got {self.window}")
        if self.rays_per_frame < 1:
            raise ValueError(f"mapper.rays_per_frame must be >= 1, got {self.rays_per_frame}")
        if not self.lr > 0 or self.pose_lr < 0:
            raise ValueError(
                f"mapper: need lr > 0 and pose_lr >= 0, got lr={self.lr}, pose_lr={self.pose_lr}"
            )
        if not self.final_share >= 0:
            raise ValueError(f"mapper.final_share must be >= 0, got {self.final_share}")
        if len(self.grid) != 2 or min(self.grid) < 1:
            raise ValueError(f"mapper.grid must be two positive ints, got {self.grid}")
