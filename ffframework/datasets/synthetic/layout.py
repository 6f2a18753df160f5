"""The scene: a room (floor, walls, ceiling, furniture, posters, a window) and a table.

The table carries several instances of each object class placed on it without overlaps.

World frame: metres, z up, floor at ``z = 0``, table centred on the origin with its
long side along x and its top at ``TABLE_HEIGHT``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ffframework.datasets.synthetic import meshes
from ffframework.datasets.synthetic.materials import Material
from ffframework.datasets.synthetic.objects import (
    BUILDERS,
    PART_NAMES,
    SCALE_RANGE,
    ObjectModel,
    Part,
)

TABLE_HEIGHT = 0.75
TABLE_THICKNESS = 0.035
ROOM = {"x": (-2.6, 2.4), "y": (-2.4, 2.0), "z": 2.7}
IGNORE = 255
#: Fraction of the table length (from its -x end) holding one instance of every class
#: in ``explore`` layouts; the other instances go beyond it.
START_ZONE = 0.4


class LayoutError(RuntimeError):
    """The objects could not be placed (the generator retries with another layout)."""


@dataclass
class SceneObject:
    """An object placed in the world.

    Attributes:
        cls: Class name (``room`` for the unlabelled surroundings).
        class_id: Id in ``.label.png`` (255 = ignore for the room).
        instance_id: Id in ``.instance.png`` (0 for the room).
        parts: Geometry pieces (local frame).
        transform: ``(4, 4)`` local-to-world similarity (rotation, uniform scale, translation).
        scale: The uniform scale.
        info: Colours/sizes for ``instances.json``.
    """

    cls: str
    class_id: int
    instance_id: int
    parts: list[Part]
    transform: np.ndarray
    scale: float = 1.0
    info: dict = field(default_factory=dict)

    def part_id(self, part: Part) -> int:
        """The ``.part.png`` id of one of this object's parts (0 when it has none)."""
        return PART_NAMES.get(part.part, 0) if part.part else 0


def _rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _transform(rot: np.ndarray, scale: float, t) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = rot * scale
    out[:3, 3] = t
    return out


def _obb_overlap(a: tuple, b: tuple, gap: float) -> bool:
    """Separating-axis test of 2D oriented boxes ``(cx, cy, hx, hy, yaw)`` grown by ``gap / 2``."""
    axes = []
    for _, _, _, _, yaw in (a, b):
        c, s = np.cos(yaw), np.sin(yaw)
        axes += [np.array([c, s]), np.array([-s, c])]
    d = np.array([b[0] - a[0], b[1] - a[1]])
    for ax in axes:
        ra = sum(abs(h * (ax @ v)) for h, v in zip(a[2:4], _box_axes(a[4]), strict=True)) + gap / 2
        rb = sum(abs(h * (ax @ v)) for h, v in zip(b[2:4], _box_axes(b[4]), strict=True)) + gap / 2
        if abs(d @ ax) > ra + rb:
            return False
    return True


def _box_axes(yaw: float) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([c, s]), np.array([-s, c])


#: Thickness of the floor, ceiling and wall slabs (m).
_SHELL_THICKNESS = 0.05


def room_objects(rng: np.random.Generator, table_size: tuple[float, float]) -> list[SceneObject]:
    """Floor, walls, ceiling, skirting, a window, posters, a cabinet and two chairs (all ignore).

    The random choices are drawn in a fixed order (wall colour, window, posters, cabinet,
    chairs), so a seed always gives the same room.
    """
    wall_hue = _wall_colour(rng)
    parts = _floor_and_ceiling() + _walls(wall_hue) + _skirting()
    parts += _window(rng)
    parts += _posters(rng)
    parts += _cabinet(rng)
    parts += _chairs(rng, table_size)
    return [SceneObject("room", IGNORE, 0, parts, np.eye(4))]


def _wall_colour(rng: np.random.Generator) -> list[float]:
    """One of four wall paints, sRGB ``[r, g, b]``."""
    return [
        [0.86, 0.84, 0.78],
        [0.78, 0.84, 0.86],
        [0.88, 0.82, 0.74],
        [0.8, 0.83, 0.76],
    ][int(rng.integers(4))]


def _floor_and_ceiling() -> list[Part]:
    """A wooden plank floor below ``z = 0`` and a white ceiling above ``ROOM["z"]``."""
    (x0, x1), (y0, y1), zc = ROOM["x"], ROOM["y"], ROOM["z"]
    t = _SHELL_THICKNESS
    wood_floor = {"base": [0.55, 0.38, 0.22], "dark": [0.36, 0.23, 0.12]}
    return [
        Part(
            meshes.box((x1 - x0, y1 - y0, t), ((x0 + x1) / 2, (y0 + y1) / 2, -t / 2)),
            Material("planks", wood_floor),
        ),
        Part(
            meshes.box((x1 - x0, y1 - y0, t), ((x0 + x1) / 2, (y0 + y1) / 2, zc + t / 2)),
            Material("paint", {"base": [0.93, 0.93, 0.92]}),
        ),
    ]


def _walls(wall_hue: list[float]) -> list[Part]:
    """The four walls in ``wall_hue``; the far (+y) one in a darker accent colour."""
    (x0, x1), (y0, y1), zc = ROOM["x"], ROOM["y"], ROOM["z"]
    t = _SHELL_THICKNESS
    wall = Material("paint", {"base": wall_hue}, {"offset": 3.0})
    accent = Material(
        "paint", {"base": [round(c * 0.8, 3) for c in wall_hue[::-1]]}, {"offset": 5.0}
    )
    return [
        Part(meshes.box((t, y1 - y0, zc), (x0 - t / 2, (y0 + y1) / 2, zc / 2)), wall),
        Part(meshes.box((t, y1 - y0, zc), (x1 + t / 2, (y0 + y1) / 2, zc / 2)), wall),
        Part(meshes.box((x1 - x0, t, zc), ((x0 + x1) / 2, y0 - t / 2, zc / 2)), wall),
        Part(meshes.box((x1 - x0, t, zc), ((x0 + x1) / 2, y1 + t / 2, zc / 2)), accent),
    ]


def _skirting() -> list[Part]:
    """White skirting boards along the foot of the four walls."""
    (x0, x1), (y0, y1) = ROOM["x"], ROOM["y"]
    skirting = Material("plastic", {"base": [0.95, 0.95, 0.94]})
    s = 0.08
    return [
        Part(meshes.box((x1 - x0, 0.015, s), ((x0 + x1) / 2, y1 - 0.0075, s / 2)), skirting),
        Part(meshes.box((x1 - x0, 0.015, s), ((x0 + x1) / 2, y0 + 0.0075, s / 2)), skirting),
        Part(meshes.box((0.015, y1 - y0, s), (x0 + 0.0075, (y0 + y1) / 2, s / 2)), skirting),
        Part(meshes.box((0.015, y1 - y0, s), (x1 - 0.0075, (y0 + y1) / 2, s / 2)), skirting),
    ]


def _window(rng: np.random.Generator) -> list[Part]:
    """A window on the far (+y) wall: a frame and two bright (emitting) panes."""
    y1 = ROOM["y"][1]
    wx = rng.uniform(-1.0, 0.6)
    parts = [
        Part(
            meshes.box((1.2, 0.02, 1.1), (wx, y1 - 0.01, 1.6)),
            Material("plastic", {"base": [0.9, 0.9, 0.9]}),
        )
    ]
    for dx in (-0.29, 0.29):
        parts.append(
            Part(
                meshes.box((0.52, 0.02, 0.96), (wx + dx, y1 - 0.02, 1.6)),
                Material("paint", {"base": [0.75, 0.85, 0.95]}, {"offset": 9.0}, emission=1.6),
            )
        )
    return parts


def _posters(rng: np.random.Generator) -> list[Part]:
    """A poster on each side (x) wall and one on the near (-y) wall."""
    (x0, x1), (y0, _) = ROOM["x"], ROOM["y"]
    parts = []
    for k, (x, y, sx, sy) in enumerate(
        [
            (x0 + 0.02, rng.uniform(-1.2, 0.8), 0.01, 0.7),
            (x1 - 0.02, rng.uniform(-1.2, 0.8), 0.01, 0.6),
        ]
    ):
        size = 0.5 + 0.3 * rng.random()
        parts.append(
            Part(
                meshes.box((sx, sy, size), (x, y, 1.55)),
                Material(
                    "poster",
                    {},
                    {"size": size, "cells": 5, "seed": k * 17 + int(rng.integers(1000))},
                ),
            )
        )
    parts.append(
        Part(
            meshes.box((0.7, 0.02, 0.5), (rng.uniform(-1.5, 1.2), y0 + 0.02, 1.5)),
            Material("poster", {}, {"size": 0.7, "cells": 4, "seed": int(rng.integers(1000))}),
        )
    )
    return parts


def _cabinet(rng: np.random.Generator) -> list[Part]:
    """A wooden cabinet against the far (+y) wall with a blue box on top."""
    y1 = ROOM["y"][1]
    cab = Material(
        "wood", {"base": [0.85, 0.82, 0.76], "dark": [0.7, 0.66, 0.6]}, {"ring_freq": 12.0}
    )
    cx = rng.uniform(1.2, 1.8)
    return [
        Part(meshes.box((0.9, 0.45, 0.9), (cx, y1 - 0.23, 0.45)), cab),
        Part(
            meshes.box((0.2, 0.2, 0.3), (cx - 0.2, y1 - 0.25, 1.05)),
            Material("plastic", {"base": [0.2, 0.35, 0.6]}),
        ),
    ]


def _chairs(rng: np.random.Generator, table_size: tuple[float, float]) -> list[Part]:
    """Two chairs (seat, back, four legs) facing the table from its two long sides."""
    fabric = Material("paint", {"base": [0.25, 0.28, 0.33]}, {"offset": 7.0})
    ly = table_size[1] / 2
    parts = []
    for cx_, yaw in ((rng.uniform(-0.4, 0.4), 0.0), (rng.uniform(-0.5, 0.5), np.pi)):
        sgn = 1 if yaw == 0.0 else -1
        cy = sgn * (ly + 0.35)
        chair = [
            meshes.box((0.45, 0.45, 0.05), (cx_, cy, 0.45)),
            meshes.box((0.45, 0.05, 0.45), (cx_, cy + sgn * 0.2, 0.7)),
        ]
        for dx in (-0.2, 0.2):
            for dy in (-0.2, 0.2):
                chair.append(meshes.box((0.03, 0.03, 0.45), (cx_ + dx, cy + dy, 0.225)))
        parts.append(Part(meshes.Mesh.concat(chair), fabric))
    return parts


def table_object(rng: np.random.Generator, table_size: tuple[float, float]) -> SceneObject:
    """The table: wood-grain top and four legs (class 0, instance 1)."""
    L, D = table_size  # noqa: N806
    tones = [
        ([0.62, 0.42, 0.25], [0.42, 0.26, 0.13]),
        ([0.78, 0.62, 0.42], [0.6, 0.44, 0.28]),
        ([0.45, 0.28, 0.17], [0.28, 0.16, 0.09]),
    ]
    base, dark = tones[int(rng.integers(len(tones)))]
    top = meshes.box((L, D, TABLE_THICKNESS), (0.0, 0.0, TABLE_HEIGHT - TABLE_THICKNESS / 2))
    legs = [
        meshes.box(
            (0.05, 0.05, TABLE_HEIGHT - TABLE_THICKNESS),
            (sx * (L / 2 - 0.07), sy * (D / 2 - 0.07), (TABLE_HEIGHT - TABLE_THICKNESS) / 2),
        )
        for sx in (-1, 1)
        for sy in (-1, 1)
    ]
    wood = Material(
        "wood",
        {"base": base, "dark": dark},
        {"ring_freq": 30.0, "offset": float(rng.uniform(0, 5))},
    )
    return SceneObject(
        "table",
        0,
        1,
        [
            Part(top, wood),
            Part(meshes.Mesh.concat(legs), Material("plastic", {"base": [0.15, 0.15, 0.16]})),
        ],
        np.eye(4),
        info={"colour": base, "size": [L, D, TABLE_HEIGHT]},
    )


def place_objects(
    rng: np.random.Generator,
    classes: list[str],
    instances: int,
    table_size: tuple[float, float],
    explore: bool,
) -> list[SceneObject]:
    """Instances of each class on the table, without overlaps; books sometimes stacked.

    In ``explore`` layouts the first instance of every class lies in the start zone
    (the first :data:`START_ZONE` of the table from its -x end) and the others
    beyond it, so that the exploring camera reveals new instances.

    Raises:
        LayoutError: The objects do not fit (fewer instances or a larger table needed).
    """
    L, D = table_size  # noqa: N806
    placed: list[tuple] = []  # footprints (cx, cy, hx, hy, yaw)
    objects: list[SceneObject] = []
    books: list[tuple[SceneObject, float]] = []  # (object, top z)
    class_ids = {c: i + 1 for i, c in enumerate(classes)}
    next_id = 2
    for cls, k in _placement_order(classes, instances):
        model: ObjectModel = BUILDERS[cls](rng)
        scale = float(rng.uniform(*SCALE_RANGE[cls]))
        hx, hy = model.half_extent[0] * scale, model.half_extent[1] * scale
        if cls == "book" and books and rng.random() < 0.4 and not (explore and k == 0):
            obj, ztop = _stacked_book(rng, books, model, scale, class_ids[cls], next_id)
            books.append((obj, ztop))
            objects.append(obj)
            next_id += 1
            continue
        lo, hi = _x_range(k, L, explore)
        fp = _free_footprint(rng, (hx, hy), (lo, hi), placed, f"{cls} #{k}", table_size)
        placed.append(fp)
        obj = _on_table(rng, cls, model, scale, fp, class_ids[cls], next_id)
        next_id += 1
        objects.append(obj)
        if cls == "book":
            books.append((obj, TABLE_HEIGHT + model.height * scale))
    _renumber_instances(objects)
    return objects


def _placement_order(classes: list[str], instances: int) -> list[tuple[str, int]]:
    """``(class, instance index)`` pairs, big footprints first so the small ones fill the gaps.

    Within a size group the first instance of every class comes before the others,
    then classes keep their order in ``classes``.
    """
    return sorted(
        [(c, k) for c in classes for k in range(instances)],
        key=lambda ck: (
            -{"keyboard": 4, "book": 3, "box": 2}.get(ck[0], 1),
            ck[1] > 0,
            classes.index(ck[0]),
            ck[1],
        ),
    )


def _stacked_book(
    rng: np.random.Generator,
    books: list[tuple[SceneObject, float]],
    model: ObjectModel,
    scale: float,
    class_id: int,
    instance_id: int,
) -> tuple[SceneObject, float]:
    """A book lying on a random book of ``books``, slightly shifted and turned.

    Args:
        rng: Random source.
        books: Books placed so far with the height of their top.
        model: The new book's geometry.
        scale: Its uniform scale.
        class_id: Its class id.
        instance_id: Its (provisional) instance id.

    Returns:
        The book and the height of its top (where the next stacked book lies).
    """
    base_obj, ztop = books[int(rng.integers(len(books)))]
    bx, by = base_obj.transform[:2, 3]
    yaw = float(
        np.arctan2(base_obj.transform[1, 0], base_obj.transform[0, 0]) + rng.uniform(-0.35, 0.35)
    )
    t = (bx + rng.uniform(-0.015, 0.015), by + rng.uniform(-0.015, 0.015), ztop)
    obj = SceneObject(
        "book",
        class_id,
        instance_id,
        model.parts,
        _transform(_rot_z(yaw), scale, t),
        scale,
        model.info,
    )
    return obj, ztop + model.height * scale


def _x_range(k: int, length: float, explore: bool) -> tuple[float, float]:
    """The span of x where instance ``k`` of a class may lie on a table ``length`` long.

    ``explore`` layouts keep the first instance in the start zone and the others beyond
    it (with a gap of 5% of the length); other layouts use the whole table.
    """
    if not explore:
        return -length / 2, length / 2
    if k == 0:
        return -length / 2, -length / 2 + START_ZONE * length
    return -length / 2 + (START_ZONE + 0.05) * length, length / 2


def _free_footprint(
    rng: np.random.Generator,
    half_size: tuple[float, float],
    x_range: tuple[float, float],
    placed: list[tuple],
    what: str,
    table_size: tuple[float, float],
) -> tuple[float, float, float, float, float]:
    """A random footprint on the table that overlaps none of ``placed`` (400 tries).

    Args:
        rng: Random source.
        half_size: Half extents ``(hx, hy)`` of the object in its own frame.
        x_range: ``(lo, hi)`` span of x the footprint must stay inside.
        placed: Footprints placed so far, ``(cx, cy, hx, hy, yaw)``.
        what: The object, for the error message (``"mug #2"``).
        table_size: Table top ``(length, depth)``.

    Returns:
        The footprint ``(cx, cy, hx, hy, yaw)``.

    Raises:
        LayoutError: No free footprint was found.
    """
    L, D = table_size  # noqa: N806
    hx, hy = half_size
    lo, hi = x_range
    margin = 0.03
    for _ in range(400):
        yaw = float(rng.uniform(-np.pi, np.pi))
        c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
        ex, ey = c * hx + s * hy, s * hx + c * hy  # axis-aligned half extents
        if hi - lo < 2 * (ex + margin) or D < 2 * (ey + margin):
            continue
        cx = float(rng.uniform(lo + ex + margin, hi - ex - margin))
        cy = float(rng.uniform(-D / 2 + ey + margin, D / 2 - ey - margin))
        fp = (cx, cy, hx, hy, yaw)
        if not any(_obb_overlap(fp, q, 0.015) for q in placed):
            return fp
    raise LayoutError(
        f"synthetic scene: could not place {what} on a {L}x{D} m table without overlaps; "
        "use fewer instances or a larger table_size"
    )


def _on_table(
    rng: np.random.Generator,
    cls: str,
    model: ObjectModel,
    scale: float,
    footprint: tuple[float, float, float, float, float],
    class_id: int,
    instance_id: int,
) -> SceneObject:
    """An object standing on the table top at ``footprint`` (balls randomly rolled)."""
    cx, cy, _, _, yaw = footprint
    z = TABLE_HEIGHT + (model.height * scale / 2 if model.centred else 0.0)
    rot = _random_rotation(rng) if cls == "ball" else _rot_z(yaw)
    return SceneObject(
        cls,
        class_id,
        instance_id,
        model.parts,
        _transform(rot, scale, (cx, cy, z)),
        scale,
        model.info,
    )


def _renumber_instances(objects: list[SceneObject]) -> None:
    """Instance ids from 2 in a stable, readable order: by class, then position along x."""
    objects.sort(key=lambda o: (o.class_id, round(float(o.transform[0, 3]), 6), o.instance_id))
    for i, o in enumerate(objects):
        o.instance_id = i + 2
