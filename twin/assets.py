"""Where the project's robot and object descriptions live on disk."""

from __future__ import annotations

import sys
from pathlib import Path

_CANDIDATES = (
    Path(__file__).resolve().parent.parent / "urdf",  # source checkout / editable install
    Path(sys.prefix) / "share" / "fino-twin" / "urdf",  # wheel install (data files)
)


def urdf_dir() -> Path:
    for candidate in _CANDIDATES:
        if (candidate / "baxter" / "baxter.urdf").is_file():
            return candidate
    raise FileNotFoundError(
        "fino-twin's urdf/ folder was not found (looked in: "
        + ", ".join(map(str, _CANDIDATES)) + "); rebuild it with `python tools/build_baxter.py`")


def baxter_urdf() -> Path:
    return urdf_dir() / "baxter" / "baxter.urdf"
