"""Where the repository keeps FMUs, scenarios, studies and results."""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FMU_DIR = ROOT / "fmus"
DATA_DIR = ROOT / "data"
SCENARIO_DIR = DATA_DIR / "scenarios"
STUDY_DIR = DATA_DIR / "studies"


def model_fmu(model: str, fmi_version: int) -> Path:
    """The FMU ``frictwin build`` writes for one of our models."""
    return FMU_DIR / f"fmi{fmi_version}" / f"{model}.fmu"
