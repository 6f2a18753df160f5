"""``ffusion check OPTION PATH [key=value ...]``: does a dataset load, and do its frames agree?

Builds dataset option ``OPTION`` on ``PATH``, prints a summary (frames, intrinsics,
depth range and coverage, poses), compares two frames' back-projected depth (right
depth scale, intrinsics and pose direction give a small median nearest-neighbour
distance) and lists every frame a run would skip. The checks themselves live in
:mod:`ffframework.datasets.check`. Exit status 1 when the dataset does not load or
has frames that cannot be used.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from ffframework.datasets.check import scan_frames, summary, verdict


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``ffusion check OPTION PATH [key=value ...]``."""
    import yaml

    from ffframework.plugins import registry

    parser = argparse.ArgumentParser(
        prog="ffusion check", description=(__doc__ or "").splitlines()[0]
    )
    parser.add_argument(
        "option", help="dataset option: " + ", ".join(registry.available("dataset"))
    )
    parser.add_argument("path", help="dataset folder")
    parser.add_argument("overrides", nargs="*", help="dataset options as key=value (YAML values)")
    parser.add_argument("--pair", type=int, nargs=2, metavar=("I", "J"), help="frames to compare")
    parser.add_argument(
        "--no-scan", action="store_true", help="do not decode every frame to list the bad ones"
    )
    ns = parser.parse_args(argv)
    overrides: dict[str, Any] = {"path": ns.path}
    for ov in ns.overrides:
        if "=" not in ov:
            parser.error(f"override {ov!r} must look like key=value")
        k, v = ov.split("=", 1)
        overrides[k] = yaml.safe_load(v)
    from hydra.errors import InstantiationException

    try:
        if "on_bad_frame" in registry.config_for("dataset", ns.option):
            overrides.setdefault("on_bad_frame", "skip")  # build even when frame 0 is bad
        ds = registry.build_by_name("dataset", ns.option, overrides)
        bad = [] if ns.no_scan else scan_frames(ds)
        info = summary(ds, tuple(ns.pair) if ns.pair else None, [b["frame"] for b in bad])
    except InstantiationException as exc:  # the reader's own error, wrapped by Hydra
        cause = exc.__cause__ or exc
        print(f"error: {cause}", file=sys.stderr)
        return 1
    except (OSError, ValueError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    for k, v in info.items():
        print(f"{k}: {v}")
    if not ns.no_scan:
        print(f"bad_frames: {len(bad)} of {len(ds)}")
        for b in bad:
            print(f"  frame {b['frame']} (id {b['id']}): {b['file']}: {b['reason']}")
    print(f"verdict: {verdict(info)}")
    if bad:
        print(
            f"verdict: {len(bad)} frames cannot be used; `ffusion run` skips them "
            "(dataset.on_bad_frame=skip, the default) or stops at the first "
            "(dataset.on_bad_frame=error)"
        )
        return 1
    return 0
