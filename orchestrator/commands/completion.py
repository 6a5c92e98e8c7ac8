"""``frictwin completion SHELL``: the shell completion script of every command and option (made
by shtab from the parser itself; shipped names complete too), to source or install, e.g. for bash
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
    from orchestrator.cli import command_module, parser

    full = parser(every=True)
    commands = next(a for a in full._actions if isinstance(a, argparse._SubParsersAction))
    for name, sub in commands.choices.items():
        _paths(sub, shtab, _shipped(name, command_module(name)))
    sys.stdout.write(shtab.complete(full, args.shell))
    return 0


def _shipped(command: str, module) -> tuple[str, list[str]] | None:
    """(kind, names) a command's first argument may name besides a file: the shipped scenarios
    (``run``, the exports), studies (and ``all``), sweeps or calibrations."""
    shipped = getattr(module, "SHIPPED", None)
    if shipped is None and command in ("run", "export-ssp", "export-fmu"):
        from orchestrator import SCENARIOS as shipped
    if shipped is None:
        return None
    return shipped.kind, shipped.names() + (["all"] if command == "study" else [])


def _names_or_files(kind: str, names: list[str]) -> dict:
    """A shtab completion of shipped names and files (names are letters, digits and dashes)."""
    function, words = f"_frictwin_{kind}_or_file", " ".join(names)
    return {
        "bash": function,
        "zsh": function,
        "preamble": {
            "bash": f'{function}() {{\n  compgen -W "{words}" -- "$1"\n  compgen -f -- "$1"\n}}\n',
            "zsh": f"{function}() {{\n  _alternative 'names:shipped {kind}:({words})' 'files:file:_files'\n}}\n",
        },
    }


def _paths(p: argparse.ArgumentParser, shtab, shipped: tuple[str, list[str]] | None = None) -> None:
    """Arguments that name files complete as files, those named DIR as folders, a command's
    first positional also as the shipped names (``shipped``)."""
    first = next((a for a in p._actions if not a.option_strings), None)
    for action in p._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                _paths(sub, shtab)
        elif action is first and shipped is not None:
            action.complete = _names_or_files(*shipped)
        elif action.choices is None and action.nargs != 0:
            meta = " ".join(action.metavar) if isinstance(action.metavar, tuple) else str(action.metavar or "")
            if "DIR" in meta:
                action.complete = shtab.DIRECTORY
            elif action.type in (None, str) and action.dest not in ("set", "signals", "live", "scheduler"):
                action.complete = shtab.FILE
