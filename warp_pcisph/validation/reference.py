"""Published reference data shipped with the package (``warp_pcisph/data``)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

def reference_path() -> Path:
    return Path(__file__).resolve().parent.parent / "data" / "martin_moyce_1952.csv"


def load_martin_moyce(path: Path | None = None) -> dict[str, np.ndarray]:
    """Martin & Moyce (1952) surge front, n^2 = 2: {series: array (k, 2) of (T, Z/a)}."""
    path = Path(path) if path is not None else reference_path()
    out: dict[str, list] = {}
    with open(path, newline="") as f:
        rows = [line for line in f if not line.startswith("#")]
    for row in csv.DictReader(rows):
        out.setdefault(row["series"], []).append((float(row["T"]), float(row["Z_over_a"])))
    return {k: np.array(sorted(v)) for k, v in out.items()}


