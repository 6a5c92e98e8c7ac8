"""Definitions by name or by path: the one rule of every command that reads a study, sweep,
calibration or scenario.

A name (no ``/``, none of the kind's suffixes, for scenarios not an existing folder) is a file
shipped in ``data/<kind>/``: ``t2-tracking`` is ``data/studies/t2-tracking.toml``; an unknown
name is one line listing the shipped ones. Anything else is a path, read as it is.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from orchestrator.errors import UserError


@dataclass(frozen=True)
class Shipped:
    """The shipped definitions of one kind (``kind`` the word in messages, in ``folder``)."""

    kind: str
    folder: Path
    suffixes: tuple[str, ...] = (".toml",)  # an argument ending so (any case) is a path
    paths: str = "a .toml file"  # what else the argument may be, for the message
    folders: bool = False  # an existing folder is a path (an SSP folder)
    first: tuple[str, ...] = ()  # names listed first, in this order
    others: str = ""  # shipped files whose stem ends so are of another kind (calibrations' data)

    def names(self) -> list[str]:
        """The shipped names: ``first`` (those there are), then the others sorted."""
        found = sorted(p.stem for p in self.folder.glob("*.toml") if not (self.others and p.stem.endswith(self.others)))
        return [n for n in self.first if n in found] + [n for n in found if n not in self.first]

    def is_name(self, spec: str | Path) -> bool:
        text = str(spec)
        if "/" in text or os.sep in text or Path(text).suffix.lower() in self.suffixes:
            return False
        return not (self.folders and Path(text).is_dir())

    def find(self, spec: str | Path) -> Path:
        """The file ``spec`` means: a shipped one for a name (UserError for an unknown name, listing
        the shipped ones), else the path itself (its reader says if it is missing)."""
        if not self.is_name(spec):
            return Path(spec)
        names = self.names()
        if str(spec) not in names:
            raise UserError(
                f"{self.kind} {str(spec)!r}: no such {self.kind} (shipped: {', '.join(names)}, or {self.paths})"
            )
        return self.folder / f"{spec}.toml"
