"""Published reference data shipped with the package (``warp_pcisph/data``)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

DATA_DIR = Path(__file__).resolve().parent.parent / "data"


def reference_path() -> Path:
    return DATA_DIR / "martin_moyce_1952.csv"


def kleefsman_path() -> Path:
    """SPHERIC Test 2 measurements (Kleefsman et al. 2005, J. Comput. Phys. 206:363-393)."""
    return DATA_DIR / "kleefsman_2005.csv"


def load_martin_moyce(path: Path | None = None) -> dict[str, np.ndarray]:
    """Martin & Moyce (1952) surge front, n^2 = 2: {series: array (k, 2) of (T, Z/a)}."""
    path = Path(path) if path is not None else reference_path()
    out: dict[str, list] = {}
    with open(path, newline="") as f:
        rows = [line for line in f if not line.startswith("#")]
    for row in csv.DictReader(rows):
        out.setdefault(row["series"], []).append((float(row["T"]), float(row["Z_over_a"])))
    return {k: np.array(sorted(v)) for k, v in out.items()}




def load_kleefsman(path: Path | None = None) -> dict[str, np.ndarray]:
    """SPHERIC Test 2 (Kleefsman et al. 2005): {"t": times [s], "P1".."P8": gauge pressures [Pa],
    "H1".."H4": water heights [m]}, one sample per millisecond from the gate release."""
    path = Path(path) if path is not None else kleefsman_path()
    with open(path) as f:
        lines = [line for line in f if not line.startswith("#")]
    names = lines[0].strip().split(",")
    table = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    return {name: table[:, k].copy() for k, name in enumerate(names)}
