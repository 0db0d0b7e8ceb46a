"""The fixed PyBullet workload that every timing is reported beside (timings compare only as ratios to it)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

DEFAULT = Path("../shared/tools/cpu-reference.py")


def cpu_reference_s(script: Path = DEFAULT) -> float | None:
    """Seconds the reference workload took (its one printed number), or None where the script is missing."""
    if not script.is_file():
        return None
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, check=True)
    return float(out.stdout.split()[-1])
