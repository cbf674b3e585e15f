"""Where the YAML configuration of the package lives, and loading it.

The configuration files are the top-level ``configs/`` folder of the repository (installed with
``pip install -e .``).  ``TORCHMOCAP_CONFIGS`` overrides the location.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

from .errors import FormatError

#: the sampler preset of ``configs/tracking/samplers.yaml`` that ``track``, ``kitchen --track``
#: and ``demo`` use unless told otherwise
DEFAULT_PRESET = "bihs_csd"


def config_dir() -> Path:
    """The folder holding ``body/``, ``rigs/`` ... configuration files."""
    env = os.environ.get("TORCHMOCAP_CONFIGS")
    path = Path(env) if env else Path(__file__).resolve().parents[1] / "configs"
    if not path.is_dir():
        raise FileNotFoundError(
            f"torchmocap configuration folder {path} not found; install the package from its "
            "repository with `pip install -e .` or set TORCHMOCAP_CONFIGS")
    return path


def load_yaml(path: str | Path) -> Any:
    """Parse a YAML file, turning syntax errors into :class:`FormatError` with the line."""
    path = Path(path)
    if not path.is_absolute() and not path.exists():
        path = config_dir() / path
    try:
        with open(path, encoding="utf-8") as f:
            return yaml.safe_load(f)
    except yaml.MarkedYAMLError as e:
        line = e.problem_mark.line + 1 if e.problem_mark is not None else None
        raise FormatError(path, f"invalid YAML: {e.problem}", line=line) from None
