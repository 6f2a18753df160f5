"""``ffusion check dataset=OPTION dataset.path=DIR [dataset.key=value ...]``: does a dataset load?

The same grammar as ``ffusion run`` / ``eval`` / ``synth``; the short positional form
``ffusion check OPTION PATH [key=value ...]`` works too. Builds dataset option
``OPTION`` on ``PATH``, prints a summary (frames, intrinsics,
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


def _dataset_arguments(
    parser: argparse.ArgumentParser, words: Sequence[str]
) -> tuple[str, dict[str, Any]]:
    """The dataset option and its overrides from either command-line form.

    ``dataset=NAME`` and ``dataset.KEY=VALUE`` (as ``ffusion run`` takes them), or the
    positional ``NAME PATH`` followed by ``KEY=VALUE``; the forms may be mixed. Values
    are read as YAML, like Hydra's.
    """
    import yaml

    option: str | None = None
    positional: list[str] = []
    overrides: dict[str, Any] = {}
    for word in words:
        key, eq, value = word.partition("=")
        if not eq:
            positional.append(word)
        elif key == "dataset":
            option = value
        elif key.startswith("dataset."):
            overrides[key.removeprefix("dataset.")] = yaml.safe_load(value)
        elif key and "." not in key:
            overrides[key] = yaml.safe_load(value)
        else:
            parser.error(f"override {word!r} must look like dataset.key=value")
    if option is None and positional:
        option = positional.pop(0)
    if "path" not in overrides and positional:
        overrides["path"] = positional.pop(0)
    if positional:
        parser.error(f"unexpected arguments {positional}: use dataset.key=value for options")
    if option is None:
        parser.error("no dataset option: give dataset=NAME (or NAME first)")
    if "path" not in overrides:
        parser.error("no dataset folder: give dataset.path=DIR")
    return option, overrides


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``ffusion check dataset=OPTION dataset.path=DIR [dataset.key=value ...]``."""
    from ffframework.plugins import registry

    parser = argparse.ArgumentParser(
        prog="ffusion check",
        description=(__doc__ or "").splitlines()[0],
        usage="%(prog)s dataset=OPTION dataset.path=DIR [dataset.key=value ...] [--pair I J]"
        "\n       %(prog)s OPTION PATH [key=value ...] [--pair I J]",
    )
    parser.add_argument(
        "words",
        nargs="*",
        metavar="ARG",
        help="dataset=OPTION (one of: "
        + ", ".join(registry.available("dataset"))
        + "), dataset.path=DIR, dataset.key=value (YAML values)",
    )
    parser.add_argument("--pair", type=int, nargs=2, metavar=("I", "J"), help="frames to compare")
    parser.add_argument(
        "--no-scan", action="store_true", help="do not decode every frame to list the bad ones"
    )
    ns = parser.parse_intermixed_args(argv)
    option, overrides = _dataset_arguments(parser, ns.words)
    from hydra.errors import InstantiationException

    try:
        if "on_bad_frame" in registry.config_for("dataset", option):
            overrides.setdefault("on_bad_frame", "skip")  # build even when frame 0 is bad
        ds = registry.build_by_name("dataset", option, overrides)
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
