"""The ``ffusion`` command: a thin dispatcher that imports nothing heavy.

Hydra-driven subcommands (``run``, ``synth``, ``eval``, ``label``, ``export``)
take Hydra overrides, ``-m``/``--multirun``, ``--cfg job`` and the rest of
Hydra's flags. ``list`` and ``bench`` take ordinary options. A subcommand is
offered once the module implementing it exists, so ``ffusion --help`` always
tells the truth about what this installation can do.
"""

from __future__ import annotations

import importlib
import importlib.util
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass

from ffframework.cli.targets import load_target


@dataclass(frozen=True)
class Command:
    """A subcommand.

    Attributes:
        name: What the user types after ``ffusion``.
        target: ``"module:function"``; Hydra commands name the task function
            (``task(cfg) -> None``), plain commands a ``main(argv) -> int``.
        help: One line for ``ffusion --help``.
        config_name: Primary config under ``conf/`` for Hydra commands, else None.
    """

    name: str
    target: str
    help: str
    config_name: str | None = None

    @property
    def available(self) -> bool:
        """True when the implementing module is present (checked without importing it)."""
        module = self.target.split(":")[0]
        try:
            return importlib.util.find_spec(module) is not None
        except ModuleNotFoundError:
            return False


COMMANDS: tuple[Command, ...] = (
    Command("list", "ffframework.cli.list_cmd:main", "list every option of every config group"),
    Command(
        "run", "ffframework.cli.run:run_task", "run the online SLAM + feature fusion system", "run"
    ),
    Command(
        "synth",
        "ffframework.cli.synth:synth_task",
        "generate a synthetic tabletop scene",
        "synth",
    ),
    Command(
        "eval",
        "ffframework.cli.eval:eval_task",
        "run an evaluation experiment (mIoU vs baselines)",
        "eval",
    ),
    Command(
        "label",
        "ffframework.cli.label:label_task",
        "relabel a saved map offline from clicks",
        "label",
    ),
    Command(
        "export",
        "ffframework.cli.export:export_task",
        "export a saved map as a labelled mesh / point cloud",
        "export",
    ),
    Command(
        "bench",
        "ffframework.cli.bench:main",
        "benchmarks: render, frontend, ... (JSON + docs table)",
    ),
    Command(
        "check",
        "ffframework.cli.check:main",
        "check that a dataset loads and its frames agree",
    ),
)


def _usage() -> str:
    lines = [
        "usage: ffusion COMMAND [ARGS...]",
        "",
        "Feature-realistic neural fusion: real-time neural-field RGB-D SLAM with fused features.",
        "",
        "commands:",
    ]
    for cmd in COMMANDS:
        if cmd.available:
            lines.append(f"  {cmd.name:<8} {cmd.help}")
    lines += [
        "",
        "Hydra commands take overrides, e.g.:",
        "  ffusion run dataset=tum dataset.path=DIR frontend=dinov2_s14 seed=1",
        "  ffusion run -m frontend=random_projection,efficientnet_lite0",
        "  ffusion run --cfg job            # print the composed config and exit",
        "",
        "ffusion list [--json]  shows every option of every group and its provider.",
        "ffusion eval summarize DIR  gathers a sweep's results.json files into one table.",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ffusion``; returns the process exit code."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    if args[0] == "--version":
        from ffframework import __version__

        print(f"ffusion {__version__}")
        return 0
    if args[:2] == ["eval", "summarize"]:  # a plain command inside the Hydra-driven `eval`
        return int(load_target("ffframework.cli.eval:summarize_main")(args[2:]) or 0)
    by_name = {c.name: c for c in COMMANDS if c.available}
    cmd = by_name.get(args[0])
    if cmd is None:
        print(
            f"ffusion: unknown command {args[0]!r}; available commands: {', '.join(by_name)}",
            file=sys.stderr,
        )
        return 2
    if cmd.config_name is None:
        return int(load_target(cmd.target)(args[1:]) or 0)
    from ffframework.cli.hydra_app import run_hydra_command

    rest = [quote_text_override(a) for a in args[1:]] if cmd.name == "label" else args[1:]
    return run_hydra_command(cmd.name, cmd.config_name, cmd.target, rest)


def quote_text_override(arg: str) -> str:
    """``text=mug,office chair`` as one Hydra string (a bare comma list would be a sweep)."""
    key, sep, value = arg.partition("=")
    if key != "text" or not sep or not value or value[0] in "['\"" or value == "null":
        return arg
    # Hydra's quoted strings: backslashes escape only quotes (and the backslashes before one)
    value = re.sub(r"(\\*)'", lambda m: m.group(1) * 2 + "\\'", value)
    value = re.sub(r"(\\+)$", lambda m: m.group(1) * 2, value)
    return "text='" + value + "'"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
