"""The installed frictwin version (cheap to import: no sympy)."""

from importlib.metadata import PackageNotFoundError, version


def package_version() -> str:
    try:
        return version("frictwin")
    except PackageNotFoundError:
        return "0+unknown"
