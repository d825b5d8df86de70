"""`pyhil compare`: the paper's Table 3 for two runs (velocity at N random instants)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pyhil.errors import UserError
from pyhil.rig.trace import read_trace

PAPER = {"max_err_mps": 0.1071, "min_err_mps": 0.0, "std_err_mps": 0.0316, "r": 0.98, "r2": 0.96}


def compare(dir_a: Path, dir_b: Path, samples: int = 4000, seed: int = 1) -> dict[str, float]:
    if samples < 2:
        raise UserError(f"compare: {samples} samples: at least 2 instants are needed")
    a, b = read_trace(dir_a / "trace.csv"), read_trace(dir_b / "trace.csv")
    t0 = max(a["t_s"][0], b["t_s"][0])
    t1 = min(a["t_s"][-1], b["t_s"][-1])
    if t1 <= t0:
        raise UserError(f"{dir_a} and {dir_b}: the traces do not overlap in time")
    t = np.sort(np.random.default_rng(seed).uniform(t0, t1, samples))
    x = np.interp(t, a["t_s"], a["v_kmh"]) / 3.6
    y = np.interp(t, b["t_s"], b["v_kmh"]) / 3.6
    err = np.abs(x - y)
    r = float(np.corrcoef(x, y)[0, 1]) if x.std() > 0 and y.std() > 0 else float("nan")
    return {"samples": samples, "max_err_mps": float(err.max()), "min_err_mps": float(err.min()),
            "std_err_mps": float(np.std(x - y)), "r": r, "r2": r * r}


def print_table(res: dict[str, float], name_a: str, name_b: str) -> None:
    print(f"Table 3: velocity of {name_a} vs {name_b}, {res['samples']} random instants")
    print(f"{'parameter':32s} {'this run':>10s} {'paper':>8s}")
    rows = [("Maximum error (m/s)", "max_err_mps"), ("Minimum error (m/s)", "min_err_mps"),
            ("Error standard deviation (m/s)", "std_err_mps"), ("Correlation coefficient", "r"),
            ("Determination coefficient", "r2")]
    for label, key in rows:
        print(f"{label:32s} {res[key]:10.4f} {PAPER[key]:8.4f}")
