"""Writing and checking the class file of a mesh-labelled sequence (tum_desk, office_a).

The steps a class file is made with (docs/results.md, "tum_desk" and "office_a"):

    # the classes so far and the unlabelled components, over some frames (PNG + a table of
    # the largest components with their bounding boxes)
    python scripts/mesh_labels.py views office_a --frames 935,965 --out /tmp/views \
        [--class-file draft.yaml]
    # the world point under a pixel: a seed for an object
    python scripts/mesh_labels.py point office_a 965 554,343 163,260
    # the labels 65 % opaque over the frames (once the class file is done)
    python scripts/mesh_labels.py overlay office_a --frames 935,950,965,980 --out labels.png
    # one click per class on a frame at the run's resolution (the experiments' rule)
    python scripts/mesh_labels.py clicks office_a --frame 0 --resize 320,240

The mesh is fused once per ``--out`` folder (``mesh.ply`` there, reused by later calls
with the same settings). Sequences are read from ``$FFUSION_SHARED_DATA`` (default
``../shared/data``) unless ``--path`` is given.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

FOLDERS = {"tum_desk": "tum-fr1-xyz", "office_a": "sun3d-office-a"}
PALETTE = [
    (230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48),
    (145, 30, 180), (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212),
    (0, 128, 128), (220, 190, 255), (170, 110, 40), (255, 250, 200), (128, 0, 0),
]  # fmt: skip


def sequence(name: str):
    """``(reader class, LabelledSequence)`` of a labelled sequence name."""
    if name == "tum_desk":
        from ffframework.datasets.tum_desk.dataset import TUM_DESK, TUMDeskDataset

        return TUMDeskDataset, TUM_DESK
    if name == "office_a":
        from ffframework.datasets.office_a.dataset import OFFICE_A, OfficeADataset

        return OfficeADataset, OFFICE_A
    raise SystemExit(f"mesh_labels: unknown sequence {name!r}; one of {sorted(FOLDERS)}")


def sequence_path(args) -> str:
    """``--path``, else the sequence's folder under ``$FFUSION_SHARED_DATA``."""
    if args.path:
        return args.path
    root = os.environ.get("FFUSION_SHARED_DATA", "../shared/data")
    return str(Path(root) / FOLDERS[args.name])


def frame_positions(reader) -> dict[int, int]:
    """Frame id -> position in the reader."""
    return {r.id: k for k, r in enumerate(reader.records)}


def cached_mesh(args, spec, cls):
    """The reference mesh: ``--out/mesh.ply`` when made with these settings, else fused."""
    import open3d as o3d

    from ffframework.datasets.mesh_labels.generate import reference_mesh
    from ffframework.datasets.mesh_labels.mesh import canonical_order

    settings = cls.label_defaults
    out = Path(args.out) if getattr(args, "out", None) else None
    stamp = json.dumps({"path": sequence_path(args), "settings": repr(settings)})
    if out is not None and (out / "mesh.ply").is_file() and (out / "mesh.json").is_file():
        if (out / "mesh.json").read_text() == stamp:
            return canonical_order(o3d.io.read_triangle_mesh(str(out / "mesh.ply")))
    mesh = reference_mesh(spec.reader(sequence_path(args)), settings)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        o3d.io.write_triangle_mesh(str(out / "mesh.ply"), mesh)
        (out / "mesh.json").write_text(stamp)
    return mesh


def cmd_views(args) -> None:
    """Write the class and component images of the frames; print the largest components."""
    from PIL import Image, ImageDraw

    from ffframework.datasets.mesh_labels.authoring import component_views, summarise_components
    from ffframework.datasets.mesh_labels.generate import load_class_file
    from ffframework.datasets.mesh_labels.raycast import MeshCaster
    from ffframework.datasets.mesh_labels.vertex_labels import components, cut_mask, label_vertices

    cls, spec = sequence(args.name)
    cf, _ = load_class_file(args.class_file or spec.class_file)
    mesh = cached_mesh(args, spec, cls)
    v, t = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    classes, _, facts = label_vertices(v, np.asarray(mesh.vertex_normals), t, cf)
    comps = components(v, t, cut_mask(v, classes, cf) | (classes >= 0))
    reader = spec.reader(sequence_path(args))
    pos = frame_positions(reader)
    caster = MeshCaster(v, t)
    out = Path(args.out)
    for fid in (int(f) for f in args.frames.split(",")):
        frame = reader.load_frame(pos[fid])
        over, comp_img, marks = component_views(
            caster, t, classes, comps, reader.intrinsics, frame.pose_gt.numpy(), frame.rgb.numpy()
        )
        Image.fromarray(over).save(out / f"classes_{fid}.png")
        img = Image.fromarray(comp_img)
        draw = ImageDraw.Draw(img)
        for cid, u, row in marks:
            draw.text((u, row), str(cid), fill=(255, 255, 255))
        img.save(out / f"components_{fid}.png")
    print(json.dumps({"facts": facts, "components": summarise_components(v, comps)}, indent=1))


def cmd_point(args) -> None:
    """Print the world point under each pixel."""
    from ffframework.datasets.mesh_labels.authoring import mesh_point
    from ffframework.datasets.mesh_labels.raycast import MeshCaster

    cls, spec = sequence(args.name)
    mesh = cached_mesh(args, spec, cls)
    reader = spec.reader(sequence_path(args))
    frame = reader.load_frame(frame_positions(reader)[args.frame])
    caster = MeshCaster(np.asarray(mesh.vertices), np.asarray(mesh.triangles))
    for px in args.pixels:
        u, v = (float(x) for x in px.split(","))
        p = mesh_point(caster, reader.intrinsics, frame.pose_gt.numpy(), u + 0.5, v + 0.5)
        print(f"frame {args.frame} ({px}): [{p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}]")


def cmd_overlay(args) -> None:
    """Write the frames and their labels side by side, one row per frame."""
    from PIL import Image

    from ffframework.datasets.mesh_labels.authoring import overlay_labels

    cls, _ = sequence(args.name)
    ds = cls(path=sequence_path(args))
    pos = frame_positions(ds)
    rows = []
    for fid in (int(f) for f in args.frames.split(",")):
        frame = ds.load_frame(pos[fid])
        rgb = frame.rgb.numpy()
        over = overlay_labels(rgb, frame.labels.numpy(), PALETTE)
        rows.append(np.concatenate([(np.clip(rgb, 0, 1) * 255).astype(np.uint8), over], axis=1))
    Image.fromarray(np.concatenate(rows, axis=0)).save(args.out)
    print(args.out)


def cmd_clicks(args) -> None:
    """Print one click per class of a frame, as the experiments' YAML lines."""
    from ffframework.datasets.mesh_labels.authoring import class_clicks

    cls, _ = sequence(args.name)
    resize = [int(x) for x in args.resize.split(",")] if args.resize else None
    ds = cls(path=sequence_path(args), resize=resize)
    names = {
        int(k): v for k, v in json.loads((Path(ds.labels_dir) / "classes.json").read_text()).items()
    }
    frame = ds.load_frame(args.frame)
    if frame.labels is None:
        raise SystemExit(f"mesh_labels: frame {args.frame} has no labels")
    for c in class_clicks(frame.labels.numpy(), frame.depth.numpy(), names, args.frame):
        print(
            f"  - {{frame: {c['frame']}, u: {c['u']}, v: {c['v']}, class: {c['class']}}}"
            f"  # {c['distance']} px from its boundary"
        )


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    views = sub.add_parser("views", help="classes and unlabelled components over frames")
    views.add_argument("name", choices=sorted(FOLDERS))
    views.add_argument("--frames", required=True, help="frame ids, comma-separated")
    views.add_argument("--out", required=True)
    views.add_argument("--class-file", help="a draft class file (default: the committed one)")
    point = sub.add_parser("point", help="the world point under pixels of a frame")
    point.add_argument("name", choices=sorted(FOLDERS))
    point.add_argument("frame", type=int, help="frame id")
    point.add_argument("pixels", nargs="+", help="u,v at the native resolution")
    point.add_argument("--out", help="folder of the cached mesh")
    overlay = sub.add_parser("overlay", help="the labels over frames, as one PNG")
    overlay.add_argument("name", choices=sorted(FOLDERS))
    overlay.add_argument("--frames", required=True)
    overlay.add_argument("--out", required=True)
    clicks = sub.add_parser("clicks", help="one click per class on a frame")
    clicks.add_argument("name", choices=sorted(FOLDERS))
    clicks.add_argument("--frame", type=int, default=0, help="frame position in the run")
    clicks.add_argument("--resize", help="W,H of the run (e.g. 320,240)")
    for s in (views, point, overlay, clicks):
        s.add_argument("--path", help="the sequence folder")
    args = p.parse_args(argv)
    {"views": cmd_views, "point": cmd_point, "overlay": cmd_overlay, "clicks": cmd_clicks}[
        args.cmd
    ](args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
