"""The installed frictwin version (cheap to import: no sympy)."""

from functools import cache
from importlib.metadata import PackageNotFoundError, version


@cache  # reading the installed metadata is slow: once per process, not per run of a sweep
def package_version() -> str:
    try:
        return version("frictwin")
    except PackageNotFoundError:
        return "0+unknown"
