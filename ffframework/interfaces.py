"""Interfaces (ABCs) and data types shared by every component.

Conventions, everywhere in ffframework:

* Camera axes are OpenCV's: x right, y down, z forward.
* Poses are camera-to-world ``(4, 4)`` matrices (``T_wc``): ``p_w = T_wc @ p_c``.
* Depth is z-depth in metres; ``0`` means invalid.
* Pixel ``(u, v)`` is ``(column, row)``; pixel centres sit at ``+0.5``, so the
  centre of the top-left pixel is ``(0.5, 0.5)`` and an image of width ``W``
  spans ``u in [0, W]``.
* Ray directions are *z-normalised* in the camera frame (``d_c = ((u - cx) / fx,
  (v - cy) / fy, 1)``, then rotated into the world), so a sample at ray
  parameter ``t`` has camera depth ``t``; rendered depth is directly comparable
  with sensor depth.
* Images are float tensors; colour in ``[0, 1]``.

The data types are plain dataclasses of tensors; the ABCs fix the methods the
online loop calls. Components are stateless or own only their parameters: the
loop owns the map state and passes it in.
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import Tensor, nn

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Mapping

__all__ = [
    "Intrinsics",
    "Frame",
    "Rays",
    "FieldOutput",
    "RenderOutput",
    "TrackResult",
    "RGBDDataset",
    "FrontEnd",
    "Encoder",
    "SceneNetwork",
    "Renderer",
    "Tracker",
    "KeyframePolicy",
    "LabelHead",
    "Visualizer",
    "check_shape",
]


# --------------------------------------------------------------------------- shape checks


def check_shape(value: Any, expected: Sequence[Any], name: str) -> None:
    """Raise unless ``value.shape`` matches ``expected``.

    Args:
        value: A tensor or array (anything with ``.shape``).
        expected: One entry per dimension: an ``int`` the size must equal, ``None``
            for any size, or a ``str`` for any size named in the message (``"H"``,
            ``"W"``, ``"k"``; names are not compared with each other). A leading
            ``...`` stands for any number of leading dimensions, as in ``(..., 3)``.
        name: What ``value`` is, as the message names it (e.g. ``"query_field: points"``).

    Raises:
        ValueError: ``"<name> must have shape (H, W, 3), got (4, 5)"``.
    """
    shape = tuple(int(n) for n in value.shape)
    dims = tuple(expected)
    leading = bool(dims) and dims[0] is Ellipsis
    fixed = dims[1:] if leading else dims
    ok = len(shape) >= len(fixed) if leading else len(shape) == len(fixed)
    if ok and fixed:
        tail = shape[len(shape) - len(fixed) :]
        ok = all(
            e is None or isinstance(e, str) or int(e) == n for e, n in zip(fixed, tail, strict=True)
        )
    if not ok:
        parts = [
            "..."
            if e is Ellipsis
            else "*"
            if e is None
            else e
            if isinstance(e, str)
            else str(int(e))
            for e in dims
        ]
        want = f"({parts[0]},)" if len(parts) == 1 else f"({', '.join(parts)})"
        raise ValueError(f"{name} must have shape {want}, got {shape}")


# --------------------------------------------------------------------------- data types


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of an image of ``width x height`` pixels.

    Attributes:
        fx: Focal length along u, pixels.
        fy: Focal length along v, pixels.
        cx: Principal point u, pixels (pixel-centre convention above).
        cy: Principal point v, pixels.
        width: Image width ``W``.
        height: Image height ``H``.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(
                f"intrinsics: image size must be positive, got {self.width}x{self.height}"
            )
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(
                f"intrinsics: focal lengths must be positive, got fx={self.fx}, fy={self.fy}"
            )
        if not (0 <= self.cx <= self.width and 0 <= self.cy <= self.height):
            raise ValueError(
                f"intrinsics: principal point ({self.cx}, {self.cy}) lies outside the "
                f"{self.width}x{self.height} image"
            )

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - standard name
        """The ``(3, 3)`` camera matrix."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    def scaled(self, width: int, height: int) -> Intrinsics:
        """Intrinsics of the same camera resized to ``width x height`` (pixel-centre exact)."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, width, height)

    def to_tensor(self, device: torch.device | str | None = None) -> Tensor:
        """``(4,)`` tensor ``(fx, fy, cx, cy)``."""
        return torch.tensor(
            [self.fx, self.fy, self.cx, self.cy], dtype=torch.float32, device=device
        )


@dataclass
class Frame:
    """One RGB-D frame.

    Attributes:
        index: Position in the dataset (after stride/first-frame selection).
        timestamp: Seconds (dataset time, or ``index / fps`` when unknown).
        rgb: ``(H, W, 3)`` float32 in ``[0, 1]``.
        depth: ``(H, W)`` float32 metres, 0 = invalid.
        intrinsics: Camera intrinsics matching ``rgb``/``depth``.
        pose_gt: Optional ``(4, 4)`` float64 camera-to-world ground truth / reference pose.
        labels: Optional ``(H, W)`` int64 class ids; ``ignore_label`` marks pixels not scored.
        ignore_label: The ignore value of ``labels``.
        extras: Optional further per-frame data (instance ids, part ids, source paths).
    """

    index: int
    timestamp: float
    rgb: Tensor
    depth: Tensor
    intrinsics: Intrinsics
    pose_gt: Tensor | None = None
    labels: Tensor | None = None
    ignore_label: int = 255
    extras: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        h, w = self.intrinsics.height, self.intrinsics.width
        if tuple(self.rgb.shape) != (h, w, 3):
            raise ValueError(
                f"frame {self.index}: rgb has shape {tuple(self.rgb.shape)}, expected ({h}, {w}, 3)"
            )
        if tuple(self.depth.shape) != (h, w):
            raise ValueError(
                f"frame {self.index}: depth has shape {tuple(self.depth.shape)}, "
                f"expected ({h}, {w})"
            )
        if self.labels is not None and tuple(self.labels.shape) != (h, w):
            raise ValueError(
                f"frame {self.index}: labels have shape {tuple(self.labels.shape)}, "
                f"expected ({h}, {w})"
            )
        if self.pose_gt is not None and tuple(self.pose_gt.shape) != (4, 4):
            raise ValueError(
                f"frame {self.index}: pose_gt has shape {tuple(self.pose_gt.shape)}, "
                "expected (4, 4)"
            )

    @property
    def height(self) -> int:
        """Image height ``H``."""
        return self.intrinsics.height

    @property
    def width(self) -> int:
        """Image width ``W``."""
        return self.intrinsics.width

    def to(self, device: torch.device | str) -> Frame:
        """A copy with the image tensors on ``device``."""
        return replace(
            self,
            rgb=self.rgb.to(device),
            depth=self.depth.to(device),
            labels=None if self.labels is None else self.labels.to(device),
        )


@dataclass
class Rays:
    """A batch of ``N`` camera rays in world coordinates.

    Attributes:
        origins: ``(N, 3)`` camera centres.
        directions: ``(N, 3)`` z-normalised directions (see module doc): ``t`` is camera depth.
        pixels: ``(N, 2)`` pixel coordinates ``(u, v)`` they were cast through, or None.
        frame_ids: ``(N,)`` int64 index of the keyframe/frame each ray belongs to, or None.
    """

    origins: Tensor
    directions: Tensor
    pixels: Tensor | None = None
    frame_ids: Tensor | None = None

    def __post_init__(self) -> None:
        if self.origins.shape != self.directions.shape or self.origins.shape[-1:] != (3,):
            raise ValueError(
                f"rays: origins {tuple(self.origins.shape)} and directions "
                f"{tuple(self.directions.shape)} must both be (N, 3)"
            )

    def __len__(self) -> int:
        return int(self.origins.shape[0])

    def __getitem__(self, idx: Any) -> Rays:
        return Rays(
            self.origins[idx],
            self.directions[idx],
            None if self.pixels is None else self.pixels[idx],
            None if self.frame_ids is None else self.frame_ids[idx],
        )

    def split(self, chunk: int) -> Iterator[Rays]:
        """Yield consecutive chunks of at most ``chunk`` rays."""
        for start in range(0, len(self), chunk):
            yield self[start : start + chunk]


@dataclass
class FieldOutput:
    """What the scene network predicts at ``P`` points (any leading shape ``...``).

    Attributes:
        density: ``(...,)`` non-negative volume density rho.
        latent: ``(..., F)`` feature vector f (h-dim latent, or k-dim for naive rendering), or None.
        semantics: ``(..., C)`` semantic logits s, or None when there are no classes.
        colour: ``(..., 3)`` colour in ``[0, 1]``, or None when the colour head is off.
    """

    density: Tensor
    latent: Tensor | None = None
    semantics: Tensor | None = None
    colour: Tensor | None = None


@dataclass
class RenderOutput:
    """Per-ray rendering results for ``N`` rays with ``S`` samples each.

    Attributes:
        depth: ``(N,)`` rendered depth ``sum_i w_i d_i``.
        depth_var: ``(N,)`` depth variance ``sum_i w_i (d_i - D)^2``.
        weights: ``(N, S)`` volumetric weights ``w_i``.
        z_vals: ``(N, S)`` sample depths ``d_i``.
        latent: ``(N, F)`` rendered latent ``sum_i w_i f_i``, or None.
        feature: ``(N, k)`` decoded feature (``G(latent)`` for latent rendering), or None.
        semantics: ``(N, C)`` rendered semantic logits, or None.
        colour: ``(N, 3)`` rendered colour, or None.
        acc: ``(N,)`` accumulated opacity ``sum_i w_i`` (at most 1).
    """

    depth: Tensor
    depth_var: Tensor
    weights: Tensor
    z_vals: Tensor
    latent: Tensor | None = None
    feature: Tensor | None = None
    semantics: Tensor | None = None
    colour: Tensor | None = None
    acc: Tensor | None = None


@dataclass
class TrackResult:
    """Outcome of tracking one frame.

    Attributes:
        pose: ``(4, 4)`` camera-to-world estimate (the fallback pose when diverged).
        loss: Final tracking loss.
        iterations: Optimisation iterations run.
        diverged: True when the optimisation was rejected (NaN, blow-up, implausible jump).
        message: Why it diverged, or empty.
        good_fraction: Fraction of sampled pixels whose normalised depth error is small
            (the iMAP keyframe statistic), or None when not computed.
    """

    pose: Tensor
    loss: float
    iterations: int
    diverged: bool = False
    message: str = ""
    good_fraction: float | None = None


# --------------------------------------------------------------------------- interfaces


class RGBDDataset(abc.ABC, Sequence):
    """A finite sequence of :class:`Frame`.

    Subclasses set ``name`` and ``intrinsics`` and implement ``__len__`` and
    ``load_frame``; indexing validates the index and returns a Frame.
    """

    name: str = "dataset"
    intrinsics: Intrinsics

    @abc.abstractmethod
    def __len__(self) -> int:
        """Number of frames."""

    @abc.abstractmethod
    def load_frame(self, index: int) -> Frame:
        """Read frame ``index`` (0-based, already bounds-checked)."""

    def __getitem__(self, index: int) -> Frame:  # type: ignore[override]
        n = len(self)
        if not isinstance(index, int | np.integer):
            raise TypeError(f"{self.name}: frame index must be an int, got {type(index).__name__}")
        if index < 0:
            index += n
        if not 0 <= index < n:
            raise IndexError(f"{self.name}: frame {index} out of range (dataset has {n} frames)")
        return self.load_frame(int(index))

    def gt_trajectory(self) -> Tensor | None:
        """``(N, 4, 4)`` reference camera-to-world poses, or None when the dataset has none."""
        return None

    def timestamps(self) -> list[float]:
        """Frame timestamps in seconds."""
        return [float(i) for i in range(len(self))]

    @property
    def class_names(self) -> Mapping[int, str] | None:
        """Mapping from label id to class name when the dataset has labels, else None."""
        return None


class FrontEnd(nn.Module, abc.ABC):
    """A frozen 2D feature extractor.

    Attributes:
        feature_dim: ``k``, channels of the output feature map.
        stride: Pixels of the (resized) input per output cell.
        ignore_border: ``(rows, cols)`` cells to ignore at each border of the output
            (padding artefacts); supervision skips them.
    """

    feature_dim: int
    stride: int
    ignore_border: tuple[int, int] = (0, 0)

    @abc.abstractmethod
    def forward(self, rgb: Tensor) -> Tensor:
        """Extract features.

        Args:
            rgb: ``(B, 3, H, W)`` float in ``[0, 1]``, any ``H x W``.

        Returns:
            ``(B, k, H', W')`` feature map. Cell ``(i, j)`` is taken to cover the
            image uniformly: its centre sits at pixel ``((j + 0.5) W / W', (i + 0.5) H / H')``
            (see :mod:`ffframework.frontends.sampling`).
        """


class Encoder(nn.Module, abc.ABC):
    """Positional encoding of 3D points.

    Attributes:
        out_dim: ``D``, size of the encoding.
    """

    out_dim: int

    @abc.abstractmethod
    def forward(self, points: Tensor) -> Tensor:
        """Encode ``(..., 3)`` points into ``(..., D)``."""


class SceneNetwork(nn.Module, abc.ABC):
    """The map: a neural field from 3D points to density, latent feature and semantics.

    Attributes:
        latent_dim: ``F``, size of the per-point feature output (0 when features are off).
        num_classes: Current number of semantic classes ``C`` (grows at run time).
        max_classes: Classes the semantic head can hold (:meth:`add_class` beyond it
            fails), or None when it is unbounded.
    """

    latent_dim: int
    num_classes: int
    max_classes: int | None = None

    #: True when ``forward`` accepts ``with_latent=False`` to skip the feature head
    #: (renderers use it when no features are needed).
    accepts_with_latent: bool = False

    #: True when the network is built with an ``encoder=`` of the ``encoder`` group; a
    #: network that holds its own encoding (a feature grid) sets it False and is built
    #: without one (:func:`ffframework.assembly.build_map`).
    takes_encoder: bool = True

    @abc.abstractmethod
    def forward(self, points: Tensor) -> FieldOutput:
        """Evaluate the field at ``(..., 3)`` world points.

        Implementations with :attr:`accepts_with_latent` also take a keyword
        ``with_latent: bool`` and return ``latent=None`` when it is False.
        """

    @abc.abstractmethod
    def add_class(self) -> int:
        """Grow the semantic head by one class without changing existing logits.

        Returns:
            The new class index.
        """

    def semantic_parameters(self) -> list[nn.Parameter]:
        """The parameters of the semantic head: what offline relabelling trains.

        Every other parameter stays frozen while they learn (``ffusion label``). A scene
        network with a semantic head overrides this; the default has none to train.

        Raises:
            NotImplementedError: The network declares no semantic head.
        """
        raise NotImplementedError(
            f"{type(self).__name__} declares no semantic head (semantic_parameters())"
        )

    def param_groups(self, lr: float) -> list[dict[str, Any]]:
        """The optimiser's parameter groups of this network at base learning rate ``lr``.

        Each group is a ``torch.optim`` group (``params``, ``lr``) with a ``name``; the
        mapper builds its optimiser from them. A network whose parts want their own rate
        (a feature grid beside a decoder) returns one group per part.

        Returns:
            By default one group ``"scene"`` of every parameter that requires a gradient.
        """
        params = [p for p in self.parameters() if p.requires_grad]
        return [{"params": params, "lr": float(lr), "name": "scene"}]


class Renderer(nn.Module, abc.ABC):
    """Volumetric renderer: rays through a scene network into per-ray outputs.

    Attributes:
        feature_dim: ``k``, size of the decoded feature per ray (0 = geometry only).
        scene_feature_dim: The per-point feature size the scene network must output
            (``h`` for latent rendering, ``k`` for naive rendering).
    """

    feature_dim: int
    scene_feature_dim: int

    def linear_decoder(self) -> tuple[Callable[[Tensor], Tensor] | None, nn.Linear] | None:
        """The feature decoder as ``G(x) = last(prefix(x))`` with ``last`` linear, or None.

        A readout folds a cosine head through ``last`` and classifies in the rendered
        latent space without decoding the ``k``-dim features
        (:func:`ffframework.labels.segment.latent_classifier`). ``prefix`` is None when
        ``G`` is one linear layer (paper Eq. 2). The default: no such decoder (features
        are decoded as rendered).
        """
        return None

    @abc.abstractmethod
    def forward(
        self,
        scene: SceneNetwork,
        rays: Rays,
        near: float,
        far: float,
        depth_hint: Tensor | None = None,
        *,
        features: bool = True,
        generator: torch.Generator | None = None,
    ) -> RenderOutput:
        """Render ``rays`` through ``scene`` between ``near`` and ``far`` metres.

        Args:
            scene: The scene network.
            rays: ``N`` rays.
            near: Near bound, metres.
            far: Far bound, metres.
            depth_hint: Optional ``(N,)`` measured depth (0 = unknown) for depth-guided sampling.
            features: False skips decoding features (e.g. for fast tracking).
            generator: Random generator for sample placement in ``train()`` mode
                (``eval()`` mode is deterministic).
        """

    @abc.abstractmethod
    def decode(self, latent: Tensor) -> Tensor:
        """Rendered per-ray feature ``(N, scene_feature_dim)`` to the decoded ``(N, k)``."""

    @abc.abstractmethod
    def render_band(
        self,
        scene: SceneNetwork,
        rays: Rays,
        near: float | Tensor,
        far: float | Tensor,
        depth: Tensor,
        n_samples: int = 2,
        band: float | None = None,
        *,
        features: bool = True,
        decode: bool = True,
    ) -> RenderOutput:
        """Cheap render of rays whose depth is measured: ``n_samples`` in a band around it.

        The readout of views with depth uses it (:mod:`ffframework.renderers.readout`).

        Args:
            scene: The scene network.
            rays: ``N`` rays.
            near: Near bound, float or ``(N,)``.
            far: Far bound, float or ``(N,)``.
            depth: ``(N,)`` measured depth, every entry ``> 0``.
            n_samples: Samples per ray (>= 1).
            band: Half-width of the band, metres (None: the renderer's own).
            features: Render the latent (and decode it unless ``decode`` is False).
            decode: Decode the latent with :meth:`decode`.
        """


class Tracker(abc.ABC):
    """Estimates the pose of a frame against the frozen map."""

    @abc.abstractmethod
    def track(self, frame: Frame, state: Any) -> TrackResult:
        """Track ``frame`` given the SLAM state (map, previous poses)."""


class KeyframePolicy(abc.ABC):
    """Decides when a frame becomes a keyframe and which keyframes the mapper revisits."""

    @abc.abstractmethod
    def should_add(self, frame: Frame, track_result: TrackResult, state: Any) -> bool:
        """True when ``frame`` should join the keyframe set."""

    @abc.abstractmethod
    def select(self, state: Any, n: int) -> list[int]:
        """Ids of up to ``n`` keyframes for the next mapping window."""


class LabelHead(abc.ABC):
    """Turns clicks into per-ray class predictions.

    Attributes:
        class_names: Names of the classes defined so far, in class-id order.
        uses: The :class:`RenderOutput` field :meth:`predict` reads (``"feature"`` or
            ``"semantics"``), so a caller renders only what is needed.
    """

    class_names: list[str]
    uses: str = "feature"

    def cosine_vectors(self) -> tuple[Tensor, Tensor] | None:
        """``((M, k) vectors, (M,) int64 class ids)`` when :meth:`predict` is a cosine argmax.

        Declares that :meth:`predict` gives each ray the class of the vector most
        cosine-similar to its feature (less the head's ``centre``, when it has one), so a
        readout may classify in latent space through a linear decoder
        (:meth:`Renderer.linear_decoder`). None (the default): any other rule. A subclass
        that changes :meth:`predict` states its own answer here.
        """
        return None

    @property
    def num_classes(self) -> int:
        """Number of classes defined so far."""
        return len(self.class_names)

    @abc.abstractmethod
    def add_class(self, name: str) -> int:
        """Define a new class; returns its id."""

    @abc.abstractmethod
    def predict(self, render: RenderOutput) -> Tensor:
        """``(N,)`` int64 class ids for rendered rays (``-1`` when no class is defined)."""


class Visualizer(abc.ABC):
    """Receives what the online loop wants to show or record."""

    @abc.abstractmethod
    def log_frame(self, frame_index: int, items: dict[str, Any]) -> None:
        """Log the named items of one frame (colour, depth, pose, renders, ...)."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Flush and release resources."""
