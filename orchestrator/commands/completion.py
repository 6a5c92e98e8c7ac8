"""``frictwin completion SHELL``: the shell completion script of every command and option (made
by shtab from the parser itself), to source or install, e.g. for bash
``frictwin completion bash > ~/.local/share/bash-completion/completions/frictwin``."""

from __future__ import annotations

import argparse
import sys

from orchestrator.errors import UserError

SHELLS = ("bash", "zsh")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("shell", choices=SHELLS, help="the shell to write the script for")


def run(args: argparse.Namespace) -> int:
    try:
        import shtab
    except ImportError:
        raise UserError("completion needs the package shtab: pip install shtab") from None
    from orchestrator.cli import parser

    full = parser(every=True)
    _paths(full, shtab)
    sys.stdout.write(shtab.complete(full, args.shell))
    return 0


def _paths(p: argparse.ArgumentParser, shtab) -> None:
    """Arguments that name files complete as files, and those named DIR as folders."""
    for action in p._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                _paths(sub, shtab)
        elif action.choices is None and action.nargs != 0:
            meta = " ".join(action.metavar) if isinstance(action.metavar, tuple) else str(action.metavar or "")
            if "DIR" in meta:
                action.complete = shtab.DIRECTORY
            elif action.type in (None, str) and action.dest not in ("set", "signals", "live", "scheduler"):
                action.complete = shtab.FILE
