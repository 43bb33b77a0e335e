"""The ``segtrack`` command: one sub-command per module under ``segtrack/commands/``.

Each command module defines ``add_arguments(parser)`` and ``run(args) -> int``. Modules are
imported only when their command runs, so ``segtrack stats`` never imports torch; and a command
module imports torch, Lightning and the other heavy layers inside ``run()`` (a comment at its
imports says which), so that ``segtrack <command> --help`` answers at once. Those are the only
imports inside functions.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from segtrack import __version__
from segtrack.utils.signals import SIGTERM_EXIT_STATUS, Terminated, terminate_as_interrupt

# name -> (module under segtrack.commands, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("demo", "generate the procedural dataset, train, track, evaluate, write an overlay video"),
    "stats": ("stats", "frames, masks, tracks and mask/box pixel counts of MOTS annotations"),
    "synth": ("synth", "render a built-in dataset (procedural video or replay of real annotations)"),
    "eval": ("evaluate", "score tracker results against ground truth (CLEAR-MOTS, HOTA, IDF1)"),
    "track": ("track", "run a trained model on a video, image folder or dataset (same as infer.py)"),
    "tune": ("tune", "pick tracker thresholds for a checkpoint (or, with --method classic, the classic tracker's knobs) on labelled sequences"),
    "export": ("export", "export a checkpoint as a TorchScript file for deployment"),
    "geometry": ("geometry", "distance, 3D tracks and warnings scored on KITTI 3D labels (geometry eval)"),
}


class CommandError(Exception):
    """A user-facing error: printed as ``segtrack <cmd>: error: ...`` with exit status 2."""


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="segtrack", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"segtrack {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module_name, help_text) in COMMANDS.items():
        cmd_parser = sub.add_parser(name, help=help_text, description=help_text)
        # Only the selected command's module is imported (keeps start-up light).
        if selected is None or selected == name:
            module = importlib.import_module(f"segtrack.commands.{module_name}")
            module.add_arguments(cmd_parser)
            cmd_parser.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    selected = next((a for a in argv if a in COMMANDS), None)
    parser = build_parser(selected)
    args = parser.parse_args(argv)
    terminate_as_interrupt()
    try:
        return int(args._module.run(args) or 0)
    # OSError: unreadable/unwritable paths (permissions, a folder where a file is expected) are
    # user errors too; their messages name the path.
    except (CommandError, OSError, ValueError) as err:
        print(f"segtrack {args.command}: error: {err}", file=sys.stderr)
        return 2
    except Terminated:
        print(f"segtrack {args.command}: terminated (SIGTERM); nothing half-written was left", file=sys.stderr)
        return SIGTERM_EXIT_STATUS
    except KeyboardInterrupt:
        print(f"segtrack {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
