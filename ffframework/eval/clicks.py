"""Which clicks define the classes of a scene, and when each is given to the system.

The clicks come from a file, an inline list or the dataset's own ``clicks.json``
(:func:`resolve_clicks`), are checked against the dataset's frames, and define the
scored classes in order of first appearance. The specialization experiment adds a
part click (``eval.part``) part-way through the run: on the most interior pixel of
the part (:func:`part_click`) unless placed by hand, defining a new class that
splits its parent class. :func:`scene_clicks` puts this together for one scene.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ffframework.datasets.clicks import Click, load_clicks
from ffframework.eval.groundtruth import PartSplit
from ffframework.eval.options import absolute_path, as_list, option, plain
from ffframework.labels.clicks import ClickProblem, validate_against_dataset

__all__ = ["SceneClicks", "scene_clicks", "resolve_clicks", "part_click"]


@dataclass
class SceneClicks:
    """The clicks of one scene and the classes they define.

    Attributes:
        clicks: Usable clicks in order; with a part split, the part click is the last.
        source: Where the clicks came from (a path, ``"inline"``).
        problems: The clicks dropped by validation (outside the image, unknown frame...).
        classes: Class names in class-id order (the part class last).
        schedule_at: Click -> frame at which it is given, for clicks given later than
            their own frame (``eval.clicks_at``, the part click).
        split: The part split, or None without ``eval.part``.
        snapshot_before: Label -> frame before which the map is frozen and read out
            (``{"before_part": ...}`` with a part split).
    """

    clicks: list[Click]
    source: str
    problems: list[ClickProblem]
    classes: list[str]
    schedule_at: dict[Click, int] = field(default_factory=dict)
    split: PartSplit | None = None
    snapshot_before: dict[str, int] = field(default_factory=dict)

    @property
    def coverage_clicks(self) -> list[Click]:
        """The one-click-per-class clicks: every click but the part click."""
        return self.clicks[:-1] if self.split is not None else list(self.clicks)

    @property
    def coverage_classes(self) -> list[str]:
        """The classes of :attr:`coverage_clicks` (every class but the part class)."""
        return self.classes[:-1] if self.split is not None else list(self.classes)


def scene_clicks(
    spec: Any, dataset: Any, ev: Any, id_to_name: Mapping[int, str], scene: str
) -> SceneClicks:
    """Resolve, validate and schedule the clicks of one scene; add the part click if any.

    Args:
        spec: The scene's click spec (see :func:`resolve_clicks`).
        dataset: The scene's dataset (frames as run, i.e. after ``max_frames``).
        ev: The ``eval`` config (``clicks_at``, ``part``).
        id_to_name: Dataset label id -> class name (to find the part's parent class).
        scene: Scene name, for messages.

    Raises:
        ValueError: No usable click, or an ``eval.part`` that does not match the
            clicks, the ground truth or the dataset's parts.
    """
    raw, source = resolve_clicks(spec, dataset)
    clicks, problems = validate_against_dataset(raw, dataset)
    if not clicks:
        raise ValueError(f"eval: scene {scene}: no usable click ({[p.message for p in problems]})")
    at = option(ev, "clicks_at")
    schedule_at = {c: max(int(at), c.frame) for c in clicks} if at is not None else {}
    out = SceneClicks(
        clicks, source, problems, list(dict.fromkeys(c.cls for c in clicks)), schedule_at
    )
    part_cfg = plain(option(ev, "part"))
    if part_cfg:
        _add_part_click(out, dataset, part_cfg, id_to_name)
    return out


def _add_part_click(
    sc: SceneClicks, dataset: Any, part_cfg: Mapping[str, Any], id_to_name: Mapping[int, str]
) -> None:
    """Append the part click (``eval.part``) to ``sc``, scheduled part-way through the run.

    It is given at ``part.at`` (default ``part.at_fraction`` of the run, never before
    its own frame), and the map is frozen just before it (``before_part``) so that
    the classes can also be scored as they were before the new class.
    """
    parent = str(part_cfg["parent"])
    if parent not in sc.classes:
        raise ValueError(f"eval.part.parent {parent!r} is not a clicked class ({sc.classes})")
    pclass = str(part_cfg.get("class", f"{parent}_part"))
    values = _part_values(dataset, part_cfg)
    parent_ids = [i for i, n in id_to_name.items() if n == parent]
    if not parent_ids:
        raise ValueError(f"eval.part.parent {parent!r} is not a ground-truth class ({id_to_name})")
    if part_cfg.get("click"):
        pc = part_cfg["click"]
        pclick = Click(int(pc["frame"]), float(pc["u"]), float(pc["v"]), pclass)
    else:
        pclick = _auto_part_click(dataset, part_cfg, parent_ids[0], values, pclass)
    at = part_cfg.get("at")
    if at is None:
        at = int(round(float(part_cfg.get("at_fraction", 0.5)) * (len(dataset) - 1)))
    at = max(int(at), pclick.frame)
    sc.clicks.append(pclick)
    sc.schedule_at[pclick] = at
    sc.classes.append(pclass)
    sc.split = PartSplit(parent, pclass, values)
    sc.snapshot_before = {"before_part": at}


def _click_from_mapping(entry: Mapping, where: str) -> Click:
    missing = [k for k in ("frame", "u", "v", "class") if k not in entry]
    if missing:
        raise ValueError(f"{where}: click {dict(entry)!r} lacks {', '.join(missing)}")
    return Click(int(entry["frame"]), float(entry["u"]), float(entry["v"]), str(entry["class"]))


def resolve_clicks(spec: Any, dataset: Any) -> tuple[list[Click], str]:
    """The clicks of a scene: a file, an inline list, or the dataset's own ``clicks.json``.

    Args:
        spec: A click-file path, a list of ``{frame, u, v, class}``, or None.
        dataset: The scene's dataset (its ``root/clicks.json`` is used when ``spec`` is None).

    Returns:
        ``(clicks, where they came from)``.

    Raises:
        FileNotFoundError: No clicks given and the dataset has no ``clicks.json``.
    """
    spec = plain(spec)
    if isinstance(spec, list | tuple):
        return [
            _click_from_mapping(e, f"inline clicks entry {i}") for i, e in enumerate(spec)
        ], "inline"
    if spec:
        path = absolute_path(str(spec))
        return load_clicks(path), str(path)
    own = getattr(dataset, "clicks", None)
    if callable(own):  # the synthetic scene's clicks.json, mapped to the selected/resized frames
        return list(own()), f"{getattr(dataset, 'root', 'dataset')}/clicks.json"
    root = getattr(dataset, "root", None)
    if root is not None and (Path(root) / "clicks.json").is_file():
        path = Path(root) / "clicks.json"
        return load_clicks(path), str(path)
    raise FileNotFoundError(
        f"eval: no clicks given for dataset {getattr(dataset, 'name', dataset)!r} and it has no "
        "clicks.json; pass clicks=FILE (a JSON/YAML list of {frame, u, v, class})"
    )


def part_click(
    dataset: Any, frame: int, parent_id: int, part_values: Sequence[int], cls: str
) -> Click:
    """A click on the most interior pixel (with valid depth) of a part in ``frame``.

    The part's largest connected region of ``parent_id`` pixels with a part id in
    ``part_values`` is taken and the pixel farthest from its border is clicked, as a
    user would click the middle of a mug handle.

    Raises:
        ValueError: The part is not visible in ``frame``.
    """
    from scipy import ndimage

    f = dataset[frame]
    parts = f.extras.get("part")
    if f.labels is None or parts is None:
        raise ValueError(f"eval: frame {frame} has no labels/part ids to place the part click")
    parts = np.asarray(parts)
    mask = (
        (f.labels.numpy() == parent_id) & np.isin(parts, list(part_values)) & (f.depth.numpy() > 0)
    )
    lab, n = ndimage.label(mask)
    if n == 0:
        raise ValueError(
            f"eval: no pixel of part {list(part_values)} of class id {parent_id} with valid depth "
            f"in frame {frame}; set eval.part.click to place the part click by hand"
        )
    sizes = ndimage.sum(mask, lab, index=range(1, n + 1))
    region = lab == (int(np.argmax(sizes)) + 1)
    dist = ndimage.distance_transform_edt(region)
    v, u = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return Click(int(frame), float(u) + 0.5, float(v) + 0.5, cls)


def _part_values(dataset: Any, part_cfg: Mapping[str, Any]) -> tuple[int, ...]:
    """Part ids of the split: ``part_values``, or the ids named ``part_name`` in ``parts.json``."""
    if part_cfg.get("part_values") is not None:
        return tuple(int(v) for v in as_list(part_cfg["part_values"]))
    name = str(part_cfg.get("part_name", part_cfg.get("class", "")))
    names = getattr(dataset, "part_names", None) or {}
    values = tuple(int(i) for i, n in names.items() if n == name)
    if not values:
        raise ValueError(
            f"eval.part: the dataset has no part named {name!r} (parts: {dict(names)}); "
            "set eval.part.part_values"
        )
    return values


def _auto_part_click(
    dataset: Any, part_cfg: Mapping[str, Any], parent_id: int, values: Sequence[int], cls: str
) -> Click:
    """The part click when ``eval.part.click`` does not place it.

    On frame ``part.frame`` (default 0, always a keyframe) if the part shows there, else the
    scene's own part click (``clicks_parts.json``), whose frame then becomes a keyframe when
    it arrives.
    """
    frame = int(part_cfg.get("frame", 0))
    try:
        return part_click(dataset, frame, parent_id, values, cls)
    except ValueError:
        own = getattr(dataset, "clicks", None)
        if callable(own):
            found = list(own(parts=True))
            if found:
                return Click(found[0].frame, found[0].u, found[0].v, cls)
        raise
