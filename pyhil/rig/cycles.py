"""Drive cycles: the shipped ones by name, or any CSV with columns time_s,speed_kmh."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pyhil.plant.maps import DATA_DIR, LINE, DataFileError, read_csv_columns

NAMED = {
    "ccbc": "cycle_ccbc_china_city_bus_1hz.csv",
    "manhattan": "cycle_manhattan_bus_1hz.csv",
}
MAX_GAP_S = 5.0
MAX_SPEED_KMH = 120.0


@dataclass(frozen=True)
class Cycle:
    name: str
    time_s: np.ndarray
    speed_kmh: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def distance_km(self) -> float:
        return float(np.trapezoid(self.speed_kmh / 3.6, self.time_s) / 1000.0)

    def repeated(self, n: int) -> Cycle:
        """n back-to-back copies; each copy starts one sample period after the last."""
        if n == 1:
            return self
        dt = float(np.median(np.diff(self.time_s)))
        span = self.duration_s + dt
        t = np.concatenate([self.time_s - self.time_s[0] + k * span for k in range(n)])
        return Cycle(f"{self.name} x{n}", t, np.tile(self.speed_kmh, n))

    def first(self, seconds: float) -> Cycle:
        """Only the samples up to `seconds`."""
        keep = self.time_s <= seconds
        return Cycle(f"{self.name} (first {seconds:g} s)", self.time_s[keep], self.speed_kmh[keep])

    def starting_at(self, start_s: float) -> Cycle:
        """The cycle from `start_s` on, shifted to begin at 0 s (interpolated at the cut)."""
        t, v = self.time_s, self.speed_kmh
        keep = t > start_s
        return Cycle(f"{self.name} (from {start_s:g} s)", np.concatenate(([0.0], t[keep] - start_s)),
                     np.concatenate(([float(np.interp(start_s, t, v))], v[keep])))


def load_cycle(spec: str | Path, base: Path | None = None) -> Cycle:
    """`spec` is a shipped cycle's name or a CSV path (relative to `base`)."""
    key = str(spec).lower()
    if key in NAMED:
        path, name = DATA_DIR / NAMED[key], key
    else:
        path = Path(spec)
        if base is not None and not path.is_absolute():
            path = base / path
        name = path.stem
        if path.suffix.lower() != ".csv" and not path.is_file():
            raise DataFileError(
                f"{spec}: not a shipped cycle ({', '.join(sorted(NAMED))}) nor a CSV file"
            )
    cols = read_csv_columns(path, ("time_s", "speed_kmh"))
    t, v, line = cols["time_s"], cols["speed_kmh"], cols[LINE]
    if t.size < 2:
        raise DataFileError(f"{path}: a cycle needs at least two samples")
    dt = np.diff(t)
    if (dt <= 0).any():
        i = int(np.nonzero(dt <= 0)[0][0])
        raise DataFileError(f"{path}:{line[i + 1]}: time_s must increase strictly")
    if (dt > MAX_GAP_S).any():
        i = int(np.nonzero(dt > MAX_GAP_S)[0][0])
        raise DataFileError(f"{path}:{line[i + 1]}: gap of {dt[i]:g} s in time_s (at most {MAX_GAP_S:g} s)")
    if (v < 0).any():
        i = int(np.nonzero(v < 0)[0][0])
        raise DataFileError(f"{path}:{line[i]}: negative speed_kmh {v[i]:g}")
    if (v > MAX_SPEED_KMH).any():
        i = int(np.nonzero(v > MAX_SPEED_KMH)[0][0])
        raise DataFileError(f"{path}:{line[i]}: speed_kmh {v[i]:g} beyond {MAX_SPEED_KMH:g} km/h")
    return Cycle(name, t - t[0], v)
