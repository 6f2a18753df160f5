"""Where small objects are lost: object size against the front-end's cells, per-class scores.

Reads ``results.json`` files of ``ffusion eval`` runs (one experiment, any methods and
seeds), measures each clicked class's pixel size on the scored frames (the dataset is
rebuilt from the run's config) and prints, per class: its mean area in pixels, the side
of a square of that area in pixels and in front-end cells (``--stride``, 32 for
EfficientNet-Lite's final map), and each method's IoU (mean over the files); then the
pooled IoU (TP / (TP + FP + FN) summed over the group's classes) of the small classes
(side under one cell) against that of the large ones, per method.

    python scripts/small_objects.py outputs/eval/*/results.json --stride 32
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np


def class_sizes(results: dict) -> dict[str, float]:
    """Mean pixel area of each clicked class over the scored frames of the first scene."""
    from omegaconf import OmegaConf

    from ffframework.eval.frames import EvalFrames
    from ffframework.eval.groundtruth import label_names
    from ffframework.plugins import registry

    cfg = OmegaConf.create(results["config"])
    entry = results["results"][0]
    ds = registry.build("dataset", cfg.dataset)
    names = label_names(getattr(ds, "class_names", None), cfg.eval.get("label_names"))
    frames = EvalFrames.load(ds, entry["scored_frames"], entry["classes"], names)
    area = defaultdict(list)
    for i in frames.frames:
        gt = frames.gt[i].numpy()
        for k, c in enumerate(entry["classes"]):
            n = int((gt == k).sum())
            if n:
                area[c].append(n)
    return {c: float(np.mean(v)) for c, v in area.items()}


def main() -> None:
    """Print the size and score tables of the given results files."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+", type=Path)
    ap.add_argument("--stride", type=int, default=32)
    args = ap.parse_args()
    runs = [json.loads(p.read_text()) for p in args.results]
    sizes = class_sizes(runs[0])
    iou = defaultdict(lambda: defaultdict(list))
    pix_small, pix_large = defaultdict(list), defaultdict(list)
    for r in runs:
        for m, res in r["results"][0]["methods"].items():
            cm = np.asarray(res["confusion_matrix"], dtype=np.float64)
            classes = res["classes"]
            tp, gt_n = np.diag(cm)[: len(classes)], cm[: len(classes)].sum(1)
            pred_n = cm[:, : len(classes)].sum(0)
            small = np.array([np.sqrt(sizes.get(c, 0.0)) < args.stride for c in classes])
            for c in classes:
                if res["per_class_iou"].get(c) is not None:
                    iou[m][c].append(res["per_class_iou"][c])
            for sel, out in ((small, pix_small), (~small, pix_large)):
                if sel.any():  # pooled IoU of the group: TP / (TP + FP + FN) over its pixels
                    t = tp[sel].sum()
                    out[m].append((t, t / max(gt_n[sel].sum() + pred_n[sel].sum() - t, 1)))
    methods = list(iou)
    head = ["class", "area px", "side px", f"side / {args.stride} px"]
    head += [f"IoU {m}" for m in methods]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for c in sorted(sizes, key=sizes.get):
        side = np.sqrt(sizes[c])
        row = [c, f"{sizes[c]:.0f}", f"{side:.0f}", f"{side / args.stride:.2f}"]
        row += [f"{100 * np.mean(iou[m][c]):.1f}" if iou[m][c] else "-" for m in methods]
        print("| " + " | ".join(row) + " |")
    print()
    print("| method | pooled IoU, small classes (side < 1 cell) | pooled IoU, large classes |")
    print("|---|---|---|")
    for m in methods:
        s = f"{100 * np.mean([v for _, v in pix_small[m]]):.1f}" if pix_small[m] else "-"
        la = f"{100 * np.mean([v for _, v in pix_large[m]]):.1f}" if pix_large[m] else "-"
        print(f"| {m} | {s} | {la} |")


if __name__ == "__main__":
    main()
