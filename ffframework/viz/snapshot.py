"""Pictures of a saved map for docs and reports, made headless.

* :func:`view_panels`: input colour | input depth | rendered depth | feature PCA |
  segmentation of one frame, rendered from the map, side by side;
* :func:`render_geometry`: a shaded picture of a labelled mesh or point cloud from a
  camera pose (matplotlib's Agg painter: open3d's offscreen renderer needs EGL or
  Vulkan, which headless machines often lack).

``python -m ffframework.viz.snapshot MAP OUT_DIR [--recording RRD] [--mesh PLY]
[--overlays DIR]`` writes ``demo_map_panels.png``, ``demo_recording_frame.png``,
``demo_mesh.png`` and ``demo_relabel.png``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from ffframework.interfaces import Intrinsics
from ffframework.mapfile.saved import SavedMap, load_saved_map
from ffframework.viz.mesh import LabelledGeometry
from ffframework.viz.palette import colourise_labels
from ffframework.viz.pca import pca_image


def depth_colour(
    depth: np.ndarray, vmin: float | None = None, vmax: float | None = None
) -> np.ndarray:
    """``(H, W, 3)`` uint8 turbo colouring of depth (0 = invalid, black)."""
    from matplotlib import colormaps

    d = np.asarray(depth, dtype=np.float32)
    valid = d > 0
    if not valid.any():
        return np.zeros((*d.shape, 3), np.uint8)
    lo = float(np.percentile(d[valid], 1)) if vmin is None else vmin
    hi = float(np.percentile(d[valid], 99)) if vmax is None else vmax
    t = np.clip((d - lo) / max(hi - lo, 1e-6), 0, 1)
    rgb = (colormaps["turbo"](t)[..., :3] * 255).astype(np.uint8)
    rgb[~valid] = 0
    return rgb


def view_panels(m: SavedMap, frame: int, downscale: int = 1) -> tuple[list[np.ndarray], list[str]]:
    """The panels of one keyframe (or tracked frame): images and captions.

    Returns:
        ``[rgb, depth, rendered depth, feature PCA, segmentation]`` uint8 images (inputs
        only for keyframes) and their captions.
    """
    from ffframework.viz.render import render_view

    kf = m.keyframe_of(frame)
    K = kf.intrinsics if kf is not None else m.intrinsics
    small = K.scaled(max(1, K.width // downscale), max(1, K.height // downscale))
    out = render_view(m.scene, m.renderer, small, m.pose_of(frame), m.near, m.far)
    images, captions = [], []
    depth_range = None
    if kf is not None:
        rgb = kf.rgb.numpy()
        images.append(_resize(rgb, small))
        captions.append(f"input colour (frame {frame})")
        d = kf.depth.numpy()
        v = d[d > 0]
        depth_range = (float(np.percentile(v, 1)), float(np.percentile(v, 99))) if v.size else None
        images.append(_resize(depth_colour(d, *(depth_range or (None, None))), small))
        captions.append("input depth")
    images.append(depth_colour(out["depth"].numpy(), *(depth_range or (None, None))))
    captions.append("rendered depth")
    if "feature" in out:
        mask = out["acc"].numpy() > 0.5 if "acc" in out else None
        img, _ = pca_image(out["feature"], mask=mask)
        images.append(img)
        captions.append(f"rendered features (PCA of k={out['feature'].shape[-1]})")
    c = len(m.class_names)
    if "semantics" in out and c > 0:
        seg = out["semantics"][..., :c].argmax(-1).numpy()
        images.append(colourise_labels(seg, c))
        captions.append("segmentation: " + ", ".join(m.class_names))
    return images, captions


def recording_panels(
    path: str | Path, frame: int | None = None, class_names: Sequence[str] | None = None
) -> tuple[list[np.ndarray], list[str], int]:
    """The 2D views of an ``.rrd`` at one frame, as the viewer shows them.

    Reads the recording with rerun's reader (:func:`ffframework.viz.rrd_reader.read_images`):
    input colour and depth, rendered depth, feature PCA and segmentation at ``frame``
    (default: the last frame with a segmentation, else with a render).

    Returns:
        Images, captions and the frame used.
    """
    from ffframework.viz.rerun_viz import ENTITIES
    from ffframework.viz.rrd_reader import read_images

    views = {
        key: read_images(path, ENTITIES[key])
        for key in ("rgb", "depth", "render_depth", "features_pca", "segmentation")
    }
    if frame is None:
        for key in ("segmentation", "render_depth", "rgb"):
            if views[key]:
                frame = max(views[key])
                break
    if frame is None:
        raise ValueError(f"{path}: the recording holds no images")
    size = views["rgb"][frame].shape[:2][::-1] if frame in views["rgb"] else None
    images, captions = [], []
    d_range = None
    if frame in views["depth"]:
        d = views["depth"][frame]
        v = d[d > 0]
        d_range = (float(np.percentile(v, 1)), float(np.percentile(v, 99))) if v.size else None
    for key, caption in (
        ("rgb", f"input colour (frame {frame})"),
        ("depth", "input depth"),
        ("render_depth", "rendered depth"),
        ("features_pca", "rendered features (PCA)"),
        ("segmentation", "segmentation"),
    ):
        img = views[key].get(frame)
        if img is None:
            continue
        if key in ("depth", "render_depth"):
            img = depth_colour(img, *(d_range or (None, None)))
        elif key == "segmentation":
            img = colourise_labels(
                img.astype(np.int64) - 1, len(class_names) if class_names else None
            )
            if class_names:
                caption = "segmentation: " + ", ".join(class_names)
        if size is not None and img.shape[:2][::-1] != size:
            from PIL import Image

            img = np.asarray(Image.fromarray(img).resize(size, Image.NEAREST))
        images.append(img)
        captions.append(caption)
    return images, captions, frame


def _resize(img: np.ndarray, K: Intrinsics) -> np.ndarray:
    from PIL import Image

    if img.shape[1] == K.width and img.shape[0] == K.height:
        return img
    return np.asarray(Image.fromarray(img).resize((K.width, K.height), Image.BILINEAR))


def legend(class_names: Sequence[str], height: int, width: int = 120) -> np.ndarray:
    """A ``(height, width, 3)`` panel of class colour swatches and names."""
    from PIL import Image, ImageDraw

    from ffframework.viz.palette import class_colour

    img = Image.new("RGB", (width, height), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    n = max(len(class_names), 1)
    step = max(10, min(22, (height - 4) // n))
    for i, name in enumerate(class_names):
        y = 2 + i * step
        if y + step > height:
            break
        draw.rectangle([4, y + 1, 4 + step - 4, y + step - 3], fill=class_colour(i))
        draw.text((step + 6, y + (step - 12) // 2), str(name), fill=(20, 20, 20))
    return np.asarray(img)


def compose(
    images: Sequence[np.ndarray],
    captions: Sequence[str],
    columns: int | None = None,
    same_size: bool = True,
) -> np.ndarray:
    """Tile images with captions underneath into one uint8 picture.

    Args:
        images: ``(H, W, 3)`` uint8 images.
        captions: One per image.
        columns: Images per row (default: all in one row).
        same_size: Resize every image to the first one's size (else keep each width;
            heights must match).
    """
    from PIL import Image, ImageDraw

    h, w = images[0].shape[:2]
    widths = [w if same_size else img.shape[1] for img in images]
    n = len(images)
    cols = columns or n
    rows = (n + cols - 1) // cols
    cap = 18
    total_w = max(sum(widths[r * cols : (r + 1) * cols]) + 6 * (cols + 1) for r in range(rows))
    canvas = Image.new("RGB", (total_w, rows * (h + cap + 6) + 6), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    x = 6
    for i, (img, text) in enumerate(zip(images, captions, strict=True)):
        r, c = divmod(i, cols)
        if c == 0:
            x = 6
        y = 6 + r * (h + cap + 6)
        tile = Image.fromarray(np.ascontiguousarray(img[..., :3]))
        canvas.paste(tile.resize((widths[i], h)), (x, y))
        draw.text((x + 2, y + h + 3), text[: max(8, widths[i] // 5)], fill=(20, 20, 20))
        x += widths[i] + 6
    return np.asarray(canvas)


def render_geometry(
    geom: LabelledGeometry,
    pose: np.ndarray,
    intrinsics: Intrinsics,
    *,
    point_size: float = 2.0,
    background: tuple[int, int, int] = (255, 255, 255),
) -> np.ndarray:
    """Shaded picture of a mesh (painter's algorithm) or point cloud from ``pose``.

    Args:
        geom: The geometry (vertex colours are used, shaded by the normal for meshes).
        pose: ``(4, 4)`` camera-to-world (OpenCV axes).
        intrinsics: Camera of the picture.
        point_size: Marker size for point clouds.
        background: Background colour.

    Returns:
        ``(H, W, 3)`` uint8.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import PolyCollection
    from matplotlib.figure import Figure

    K = intrinsics
    T_cw = np.linalg.inv(np.asarray(pose, dtype=np.float64))
    pc = geom.vertices.astype(np.float64) @ T_cw[:3, :3].T + T_cw[:3, 3]
    z = pc[:, 2]
    zs = np.where(z > 1e-6, z, 1e-6)
    uv = np.stack([K.fx * pc[:, 0] / zs + K.cx, K.fy * pc[:, 1] / zs + K.cy], axis=1)
    dpi = 100
    fig = Figure(figsize=(K.width / dpi, K.height / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, K.width)
    ax.set_ylim(K.height, 0)
    ax.axis("off")
    fig.patch.set_facecolor(np.asarray(background) / 255.0)
    colours = geom.colours.astype(np.float64) / 255.0
    if geom.triangles is not None and len(geom.triangles):
        tri = geom.triangles
        front = (z[tri] > 1e-3).all(axis=1)
        tri = tri[front]
        p = geom.vertices[tri].astype(np.float64)
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        view = pc[tri].mean(axis=1)
        view_w = view @ T_cw[:3, :3]  # camera->triangle direction in world axes (rotation only)
        view_w /= np.maximum(np.linalg.norm(view_w, axis=1, keepdims=True), 1e-12)
        shade = 0.35 + 0.65 * np.abs((n * view_w).sum(axis=1))
        face = colours[tri].mean(axis=1) * shade[:, None]
        order = np.argsort(-z[tri].mean(axis=1))
        coll = PolyCollection(
            uv[tri[order]],
            facecolors=np.clip(face[order], 0, 1),
            edgecolors="none",
            antialiased=False,
        )
        ax.add_collection(coll)
    else:
        keep = z > 1e-3
        order = np.argsort(-z[keep])
        ax.scatter(
            uv[keep][order, 0],
            uv[keep][order, 1],
            s=point_size,
            c=colours[keep][order],
            marker="o",
            linewidths=0,
        )
    canvas.draw()
    img = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    return img


def overview_pose(
    m: SavedMap, geom: LabelledGeometry | None = None, lift: float = 0.6
) -> np.ndarray:
    """A camera pose behind and above the first keyframe, looking at the map's centre."""
    centre = (
        geom.vertices.mean(axis=0)
        if geom is not None and len(geom.vertices)
        else m.bounds().mean(axis=0)
    )
    T0 = m.keyframes[0].pose.numpy().astype(np.float64)
    eye = T0[:3, 3] - 0.3 * T0[:3, 2] - lift * T0[:3, 1]  # back along the view, up (-y in OpenCV)
    zc = centre - eye
    zc /= np.linalg.norm(zc)
    down = T0[:3, 1]
    x = np.cross(down, zc)
    x /= np.linalg.norm(x)
    y = np.cross(zc, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, zc, eye
    return T


def _upscale(images: Sequence[np.ndarray], width: int) -> list[np.ndarray]:
    from PIL import Image

    out = []
    for img in images:
        h, w = img.shape[:2]
        if w >= width:
            out.append(img)
            continue
        size = (width, round(h * width / w))
        out.append(
            np.asarray(Image.fromarray(np.ascontiguousarray(img)).resize(size, Image.NEAREST))
        )
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m ffframework.viz.snapshot MAP OUT [options]`` (see the module doc)."""
    from PIL import Image

    from ffframework.viz.ply import read_ply

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("map", help="a saved map.pt")
    ap.add_argument("out", help="folder for the pictures")
    ap.add_argument(
        "--frame", type=int, default=None, help="frame to show (default: last keyframe)"
    )
    ap.add_argument("--recording", default=None, help="a recording.rrd to picture (2D views)")
    ap.add_argument("--mesh", nargs="+", default=None, help="exported mesh.ply files to picture")
    ap.add_argument("--overlays", default=None, help="segmentations/ folder of `ffusion label`")
    ap.add_argument("--prefix", default="demo_", help="file name prefix (default demo_)")
    ap.add_argument("--panel-width", type=int, default=240, help="upscale panels to this width")
    args = ap.parse_args(argv)
    torch.manual_seed(0)
    m = load_saved_map(args.map)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    frame = args.frame if args.frame is not None else m.keyframes[-1].frame_index
    images, captions = view_panels(m, frame)
    images = _upscale(images, args.panel_width)
    images.append(legend(m.class_names, images[0].shape[0]))
    captions = [c.split(":")[0] for c in captions] + ["classes"]
    path = out / f"{args.prefix}map_panels.png"
    Image.fromarray(compose(images, captions, same_size=False)).save(path)
    print(f"wrote {path}")
    if args.recording:
        from ffframework.viz.rrd_reader import read_class_names

        names = read_class_names(args.recording, args.frame)
        images, captions, f = recording_panels(args.recording, args.frame, names)
        images = _upscale(images, args.panel_width)
        images.append(legend(names, images[0].shape[0]))
        captions = [c.split(":")[0] for c in captions] + ["classes"]
        path = out / f"{args.prefix}recording_frame.png"
        Image.fromarray(compose(images, captions, same_size=False)).save(path)
        print(f"wrote {path} (frame {f})")
    if args.mesh:
        K = m.intrinsics
        scale = max(1.0, 320 / K.width)
        K = K.scaled(round(K.width * scale), round(K.height * scale))
        K = Intrinsics(0.75 * K.fx, 0.75 * K.fy, K.cx, K.cy, K.width, K.height)  # wider view
        imgs, caps = [], []
        for mesh_path in args.mesh:
            geom = read_ply(mesh_path)
            imgs.append(render_geometry(geom, overview_pose(m, geom, lift=0.4), K))
            info = Path(mesh_path).with_name("export.json")
            method = ""
            if info.exists():
                import json

                method = json.loads(info.read_text()).get("method", "")
            caps.append(f"mesh.method={method}" if method else Path(mesh_path).name)
        imgs.append(legend(m.class_names, imgs[0].shape[0]))
        caps.append("classes")
        path = out / f"{args.prefix}mesh.png"
        Image.fromarray(compose(imgs, caps, same_size=False)).save(path)
        print(f"wrote {path}")
    if args.overlays:
        folder = Path(args.overlays)
        frames = sorted({int(f.stem.split("_")[-1]) for f in folder.glob("segmentation_*.png")})
        imgs, caps = [], []
        for f in frames:
            over = folder / f"overlay_{f:06d}.png"
            pick = over if over.exists() else folder / f"segmentation_{f:06d}.png"
            imgs.append(np.asarray(Image.open(pick).convert("RGB")))
            caps.append(f"frame {f}" + (" (keyframe, over its image)" if over.exists() else ""))
        if imgs:
            imgs = _upscale(imgs, args.panel_width)
            imgs.append(legend(m.class_names, imgs[0].shape[0]))
            caps.append("classes")
            path = out / f"{args.prefix}relabel.png"
            Image.fromarray(compose(imgs, caps, same_size=False)).save(path)
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
