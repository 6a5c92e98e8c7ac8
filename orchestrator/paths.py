"""Where frictwin finds what it ships and where it writes by default.

In a checkout the shipped definitions are ``data/`` and the FMUs are built into ``fmus/``, both
beside the packages; an installed wheel carries its own read-only copy of both in
``orchestrator/shipped/`` (its build hook, ``setup.py``, puts them there). Default outputs go
under the current folder (``RESULTS``); caches into the per-user cache folder.
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = Path(__file__).resolve().parent / "shipped"
INSTALLED = SHIPPED.is_dir()  # an installed wheel, not a checkout
FMU_DIR = SHIPPED / "fmus" if INSTALLED else ROOT / "fmus"
DATA_DIR = SHIPPED / "data" if INSTALLED else ROOT / "data"
SCENARIO_DIR = DATA_DIR / "scenarios"
STUDY_DIR = DATA_DIR / "studies"
LAYOUT_FILE = DATA_DIR / "foxglove" / "frictwin-layout.json"
RESULTS = Path("results")  # every command's default output folder, relative to the current folder


def model_fmu(model: str, fmi_version: int) -> Path:
    """The FMU ``frictwin build`` writes for one of our models."""
    return FMU_DIR / f"fmi{fmi_version}" / f"{model}.fmu"


def shipped(path: Path) -> bool:
    """True for a file of an installed wheel's shipped data, made when the wheel was built."""
    return INSTALLED and Path(path).resolve().is_relative_to(SHIPPED)
