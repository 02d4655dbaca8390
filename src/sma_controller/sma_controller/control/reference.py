"""Strain reference generators (no rclpy): square, random steps, constant, CSV.

Every generator is deterministic and stateless for the caller: ``value(t)`` [strain
fraction, MODEL.md section 1] and ``step_index(t)`` [count] depend on t only, not on the
order of the calls. ``step_index`` is 0 before the reference becomes active and
increments at every change of the value (the activation counts as the first change), so
a consumer detects a new set point by a change of the index (``StrainReference.msg``).

**Initial delay** (thesis 7.6, MODEL.md 8, 10: the estimator's parameter conditioning at
0 V). Before ``delay`` a generator is not active: ``active(t)`` is False and ``value(t)``
returns a rest value (``low`` for square and random steps, the value for a constant, the
first row for a CSV), only so that the value is always defined. The controller must be
disabled and output 0 V while the reference is not active: the rest value is not a set
point to track.

Times [s] within 1e-9 s of a switching instant count as at or after it (ticks computed
as k * t_s may land a few ulps before the instant).
"""

from __future__ import annotations

import bisect
import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

_T_EPS = 1e-9  # [s]
MAX_STRAIN = 0.2  # [fraction] larger values are taken for percent by mistake


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name}: must be a finite number, got {value!r}")
    return float(value)


def _strain(name: str, value: Any) -> float:
    v = _number(name, value)
    if v > MAX_STRAIN:
        raise ValueError(f"{name}: {v} looks like percent; strain is a fraction "
                         f"(0.03 = 3 %), at most {MAX_STRAIN}")
    if v < 0.0:
        raise ValueError(f"{name}: strain must be >= 0, got {v}")
    return v


def check_strain(name: str, value: Any) -> float:
    """A strain set point [fraction] in [0, 0.2] as a float, else ValueError with the reason
    (a value above 0.2 is refused as percent by mistake). The check the generators apply,
    for callers that validate a value before building one (e.g. reference_node)."""
    return _strain(name, value)


def _delay(value: Any) -> float:
    v = _number("delay", value)
    if v < 0.0:
        raise ValueError(f"delay: must be >= 0, got {v}")
    return v


def _low_high(low: Any, high: Any) -> tuple[float, float]:
    lo = _strain("low", low)
    hi = _strain("high", high)
    if not lo < hi:
        raise ValueError(f"low: must be < high, got low={lo}, high={hi}")
    return lo, hi


class Reference:
    """Base class: ``value(t)``, ``step_index(t)``, ``active(t)``, ``to_dict()``."""

    kind = ""
    delay = 0.0

    def active(self, t: float) -> bool:
        """True from the initial delay on; the controller gives 0 V while False."""
        return t >= self.delay - _T_EPS

    def value(self, t: float) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    def step_index(self, t: float) -> int:  # pragma: no cover - abstract
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:  # pragma: no cover - abstract
        raise NotImplementedError

    def __call__(self, t: float) -> float:
        return self.value(t)


class Square(Reference):
    """Square wave: ``low`` until ``delay``; then each ``period`` [s] starts at ``high``
    for ``time_high`` [s] and is ``low`` for the rest (thesis P5: period 120, 40 s at 3 %,
    1 %, delay 120; P6: period 60, 20 s at 3 %). ``time_high == period`` gives a single
    step to ``high``.
    """

    kind = "square"

    def __init__(self, period: float = 60.0, time_high: float = 20.0, low: float = 0.01,
                 high: float = 0.03, delay: float = 0.0) -> None:
        self.period = _number("period", period)
        if self.period <= 0.0:
            raise ValueError(f"period: must be > 0, got {self.period}")
        self.time_high = _number("time_high", time_high)
        if not 0.0 < self.time_high <= self.period:
            raise ValueError(f"time_high: must be in (0, period={self.period}], "
                             f"got {self.time_high}")
        self.low, self.high = _low_high(low, high)
        self.delay = _delay(delay)

    def _phase(self, t: float) -> tuple[int, float]:
        x = (t - self.delay) / self.period
        n = math.floor(x + _T_EPS / self.period)
        return n, (t - self.delay) - n * self.period

    def value(self, t: float) -> float:
        if not self.active(t):
            return self.low
        _, phase = self._phase(t)
        return self.high if phase < self.time_high - _T_EPS else self.low

    def step_index(self, t: float) -> int:
        if not self.active(t):
            return 0
        n, phase = self._phase(t)
        if self.time_high >= self.period:
            return 1
        return 2 * n + (1 if phase < self.time_high - _T_EPS else 2)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "period": self.period, "time_high": self.time_high,
                "low": self.low, "high": self.high, "delay": self.delay}


class RandomSteps(Reference):
    """A new value uniform in [``low``, ``high``] every ``step_length`` [s] from
    ``delay`` on (thesis P4: 1..3 %, 120 s steps, 120 s delay); ``low`` before.

    Reproducible: step n (0-based) takes the n-th draw of
    ``numpy.random.default_rng(seed).uniform(low, high)``, drawn lazily in fixed blocks, so
    a value does not depend on which times were asked for before. ``step_index`` counts
    the step boundaries (a repeated draw, of probability 0, would still count).
    """

    kind = "random"
    _BLOCK = 64

    def __init__(self, step_length: float = 120.0, low: float = 0.01, high: float = 0.03,
                 delay: float = 0.0, seed: int = 0) -> None:
        self.step_length = _number("step_length", step_length)
        if self.step_length <= 0.0:
            raise ValueError(f"step_length: must be > 0, got {self.step_length}")
        self.low, self.high = _low_high(low, high)
        self.delay = _delay(delay)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)
        self._values: list[float] = []

    def _index(self, t: float) -> int:
        return math.floor((t - self.delay) / self.step_length + _T_EPS / self.step_length)

    def step_value(self, n: int) -> float:
        """Value of step ``n`` (0-based) [fraction]."""
        if n < 0:
            raise ValueError(f"n: must be >= 0, got {n}")
        while n >= len(self._values):
            self._values.extend(float(x) for x in self._rng.uniform(self.low, self.high,
                                                                   self._BLOCK))
        return self._values[n]

    def value(self, t: float) -> float:
        if not self.active(t):
            return self.low
        return self.step_value(self._index(t))

    def step_index(self, t: float) -> int:
        if not self.active(t):
            return 0
        return self._index(t) + 1

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "step_length": self.step_length, "low": self.low,
                "high": self.high, "delay": self.delay, "seed": self.seed}


class Constant(Reference):
    """A constant strain [fraction] from ``delay`` [s] on (step_index 1 from then)."""

    kind = "constant"

    def __init__(self, value: float = 0.02, delay: float = 0.0) -> None:
        self._value = _strain("value", value)
        self.delay = _delay(delay)

    def value(self, t: float) -> float:
        return self._value

    def step_index(self, t: float) -> int:
        return 1 if self.active(t) else 0

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "value": self._value, "delay": self.delay}


class CsvReference(Reference):
    """Rows ``time,value`` (time [s] strictly increasing, value a strain fraction), held
    from each row's time to the next one (zero-order hold). An optional header line (a
    first row that does not parse as two numbers), blank lines and ``#`` comments are
    skipped. Values above 0.2 are refused as percent. Active from the first row's time;
    before it the first value is returned.
    """

    kind = "csv"

    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        times: list[float] = []
        values: list[float] = []
        with open(path, newline="", encoding="utf-8") as fh:
            rows = [(i, r) for i, r in enumerate(csv.reader(fh), start=1)
                    if r and "".join(r).strip() and not r[0].lstrip().startswith("#")]
        for k, (line, row) in enumerate(rows):
            cells = [c.strip() for c in row if c.strip() != ""]
            try:
                if len(cells) != 2:
                    raise ValueError
                t, v = float(cells[0]), float(cells[1])
            except ValueError:
                if k == 0:
                    continue  # header
                raise ValueError(f"{path}:{line}: expected 'time,value' numbers, "
                                 f"got {row!r}") from None
            if not (math.isfinite(t) and math.isfinite(v)):
                raise ValueError(f"{path}:{line}: time and value must be finite")
            try:
                v = _strain("value", v)
            except ValueError as exc:
                raise ValueError(f"{path}:{line}: {exc}") from None
            if times and not t > times[-1]:
                raise ValueError(f"{path}:{line}: time must increase strictly "
                                 f"({t} after {times[-1]})")
            times.append(t)
            values.append(v)
        if not times:
            raise ValueError(f"{path}: no 'time,value' rows")
        self.times = times
        self.values = values
        self.delay = times[0]
        # index after row j: 1 + number of value changes among rows 0..j
        idx = [1]
        for j in range(1, len(values)):
            idx.append(idx[-1] + (1 if values[j] != values[j - 1] else 0))
        self._indices = idx

    def _row(self, t: float) -> int:
        return bisect.bisect_right(self.times, t + _T_EPS) - 1

    def value(self, t: float) -> float:
        return self.values[max(self._row(t), 0)]

    def step_index(self, t: float) -> int:
        j = self._row(t)
        return 0 if j < 0 else self._indices[j]

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "path": self.path}


_KINDS: dict[str, type[Reference]] = {
    "square": Square,
    "random": RandomSteps,
    "random_steps": RandomSteps,
    "constant": Constant,
    "csv": CsvReference,
}


def make_reference(kind: str, **kw: Any) -> Reference:
    """Generator by name: ``square``, ``random`` (or ``random_steps``), ``constant``,
    ``csv``; keyword arguments as the classes'. Unknown kinds or arguments raise
    ValueError."""
    try:
        cls = _KINDS[str(kind).lower()]
    except KeyError:
        raise ValueError(f"kind: unknown reference {kind!r}; known: "
                         f"{', '.join(sorted(_KINDS))}") from None
    try:
        return cls(**kw)
    except TypeError as exc:
        raise ValueError(f"{kind}: bad arguments {sorted(kw)}: {exc}") from None


def from_dict(d: dict[str, Any]) -> Reference:
    """Generator from a mapping such as a YAML config: ``{kind: square, period: 60, ...}``
    (``type`` is accepted for ``kind``). ``to_dict()`` gives it back."""
    if not isinstance(d, dict):
        raise ValueError(f"reference config: expected a mapping, got {type(d).__name__}")
    kw = dict(d)
    kind = kw.pop("kind", None)
    alt = kw.pop("type", None)
    if kind is None:
        kind = alt
    if kind is None:
        raise ValueError("kind: missing in reference config")
    return make_reference(kind, **kw)
