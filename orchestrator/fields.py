"""Checked fields of TOML input files (scenarios, studies, ...): each error names the field."""

from __future__ import annotations

import math
import os
import stat
import tomllib
from pathlib import Path

from orchestrator.errors import UserError

MAX_TOML = 64 << 20  # the largest TOML input file read (bytes)


def read_toml(path: Path, what: str) -> tuple[dict, str]:
    """(table, text) of a TOML file; UserError for a missing, unreadable or malformed file."""
    path = Path(path)
    try:
        if not stat.S_ISREG(os.stat(path).st_mode) and not path.is_dir():  # a FIFO, a device: never read
            raise UserError(f"{path}: not a regular file (a {what} file is TOML)")
        if os.stat(path).st_size > MAX_TOML:
            raise UserError(f"{path}: {os.stat(path).st_size:,} bytes, more than a {what} file may have ({MAX_TOML:,})")
        text = path.read_text()
    except FileNotFoundError:
        raise UserError(f"{path}: no such {what} file") from None
    except IsADirectoryError:
        raise UserError(f"{path}: is a directory, not a {what} file") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise UserError(f"{path}: not a text file (a {what} file is TOML)") from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: TOML syntax error: {exc}") from None
    except RecursionError:
        raise UserError(f"{path}: TOML nested too deeply") from None


def table(value, where: str) -> dict:
    if not isinstance(value, dict):
        raise UserError(f"{where}: expected a table, got {value!r}")
    return value


def check_keys(data: dict, allowed: set[str], where: str) -> None:
    """UserError for the first key of ``data`` not in ``allowed``."""
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise UserError(f"{where}: unknown field {unknown[0]!r} (allowed: {', '.join(sorted(allowed))})")


def number(value, where: str, integer: bool = False) -> float | int:
    """A finite TOML number (an integer if asked)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise UserError(f"{where}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise UserError(f"{where}: expected a finite number, got {value!r}")
    if integer and not float(value).is_integer():
        raise UserError(f"{where}: expected an integer, got {value!r}")
    return int(value) if integer else value


def positive(value, where: str, what: str = "a positive time in seconds") -> float:
    """A finite number above zero."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value < math.inf:
        raise UserError(f"{where}: expected {what}, got {value!r}")
    return float(value)


def string(data: dict, key: str, where: str, default: str | None = None) -> str:
    """``data[key]`` as a string; required (non-empty) when there is no default."""
    value = data.get(key, default)
    if not isinstance(value, str) or (default is None and not value):
        raise UserError(f"{where}.{key}: expected a string, got {value!r}")
    return value


def string_list(value, where: str, what: str = "strings") -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise UserError(f"{where}: expected a list of {what}")
    return list(value)


def window(value, where: str) -> tuple[float, float]:
    """[start, end] in seconds with 0 <= start < end (end may be inf)."""
    if (
        not isinstance(value, list)
        or len(value) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        or math.isnan(value[0])
        or math.isnan(value[1])
        or not value[0] < value[1]
        or value[0] < 0
    ):
        raise UserError(
            f"{where}: expected [start, end] in seconds with 0 <= start < end (end may be inf), got {value!r}"
        )
    return float(value[0]), float(value[1])
