"""Measured curves: the Curve type and the file reader. (Part of the ``sma_plant.identify``
package.)
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


# --------------------------------------------------------------------------------------
# Measured curves


@dataclass
class Curve:
    """One measured curve: a heating and the cooling back at a (nominally) constant load.

    ``temperature`` [degC], ``strain`` [fraction, from the hot length], ``stress_log``
    [MPa] as logged, ``time`` [s] or None; ``stress`` [MPa] is the median of the log.
    """

    name: str
    temperature: np.ndarray
    strain: np.ndarray
    stress_log: np.ndarray
    time: np.ndarray | None = None
    stress: float = field(init=False)

    def __post_init__(self) -> None:
        self.temperature = np.asarray(self.temperature, dtype=float)
        self.strain = np.asarray(self.strain, dtype=float)
        self.stress_log = np.asarray(self.stress_log, dtype=float)
        n = self.temperature.size
        if n < 4:
            raise ValueError(f"{self.name}: a curve needs at least 4 points, got {n}")
        if self.strain.size != n or self.stress_log.size != n:
            raise ValueError(f"{self.name}: columns of different lengths")
        for label, arr in (("temperature", self.temperature), ("strain", self.strain),
                           ("stress", self.stress_log)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{self.name}: non-finite {label} values")
        if np.max(np.abs(self.strain)) >= 0.2:
            raise ValueError(
                f"{self.name}: strain must be a fraction (0.04 = 4 %), max |strain| = "
                f"{np.max(np.abs(self.strain)):.3g}; was it logged in percent?")
        self.stress = float(np.median(self.stress_log))

    @property
    def i_max(self) -> int:
        """Index of the (first) maximum temperature: the end of the heating branch."""
        return int(np.argmax(self.temperature))

    @property
    def heating(self) -> np.ndarray:
        """Boolean mask of the heating branch (up to and including the maximum)."""
        m = np.zeros(self.temperature.size, dtype=bool)
        m[: self.i_max + 1] = True
        return m

    def subsample(self, max_points: int | None) -> Curve:
        """At most ``max_points`` evenly spaced points, always keeping both ends and the
        maximum temperature (so that the branches keep their ranges)."""
        n = self.temperature.size
        if max_points is None or max_points >= n:
            return self
        if max_points < 4:
            raise ValueError("max_points must be >= 4")
        idx = np.unique(np.concatenate([
            np.round(np.linspace(0, n - 1, max_points)).astype(int), [self.i_max]]))
        return Curve(self.name, self.temperature[idx], self.strain[idx], self.stress_log[idx],
                     None if self.time is None else self.time[idx])


_ALIASES = {
    "temperature": "temperature", "temp": "temperature", "t1": "temperature",
    "strain": "strain", "eps": "strain",
    "stress": "stress", "sigma": "stress",
    "time": "time", "t": "time",
}


def read_curve(path: str | Path) -> Curve:
    """Read a curve file: flexinol format or CSV (see the module docstring).

    The header names the columns (case-insensitive; units in brackets or after an
    underscore, e.g. ``temperature_degC``, are ignored). Required: temperature [degC],
    strain [fraction], stress [MPa]; optional: time [s] (rows are then sorted by time).
    """
    path = Path(path)
    with open(path, encoding="utf-8") as fh:
        lines = [ln for ln in fh.read().splitlines() if ln.strip() and not ln.startswith("#")]
    if not lines:
        raise ValueError(f"{path}: empty file")
    header = lines[0]
    if "," in header or ";" in header:
        delim = "," if "," in header else ";"
        rows = list(csv.reader(lines, delimiter=delim))
    else:
        rows = [ln.split() for ln in lines]
    names = [_column_name(c) for c in rows[0]]
    cols: dict[str, int] = {}
    for i, n in enumerate(names):
        key = _ALIASES.get(n)
        if key is not None and key not in cols:
            cols[key] = i
    missing = [k for k in ("temperature", "strain", "stress") if k not in cols]
    if missing:
        raise ValueError(
            f"{path}: header {rows[0]!r} lacks column(s) {', '.join(missing)} "
            "(expected Temperature Strain Stress, optionally Time)")
    try:
        data = np.array([[float(r[cols[k]]) for k in cols] for r in rows[1:] if r],
                        dtype=float)
    except (ValueError, IndexError) as exc:
        raise ValueError(f"{path}: malformed data row ({exc})") from None
    if data.ndim != 2 or data.shape[0] == 0:
        raise ValueError(f"{path}: no data rows")
    col = {k: data[:, j] for j, k in enumerate(cols)}
    t = col.get("time")
    if t is not None:
        order = np.argsort(t, kind="stable")
        col = {k: v[order] for k, v in col.items()}
        t = col["time"]
    return Curve(path.name, col["temperature"], col["strain"], col["stress"], t)


def _column_name(raw: str) -> str:
    n = raw.strip().strip('"').lower()
    for sep in ("[", "(", "_", " "):
        n = n.split(sep)[0]
    return n
