"""Reading the YAML files of a hand-eye dataset, with one-line errors naming the file."""

from __future__ import annotations

from pathlib import Path

import yaml

from deftrack.errors import CalibrationError


def read_yaml(path: str | Path, what: str) -> object:
    """The parsed content of ``path``; ``what`` names it in the error ("board file", "poses file")."""
    p = Path(path)
    if not p.is_file():
        raise CalibrationError(f"{p}: {what} not found")
    try:
        return yaml.safe_load(p.read_text())
    except yaml.YAMLError:
        raise CalibrationError(f"{p}: not valid YAML") from None
