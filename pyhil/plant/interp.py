"""Scalar table interpolation without numpy on the per-step path (numpy's per-call
overhead on scalars is larger than the whole lookup)."""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence


class Lut1:
    """Piecewise-linear y(x), clamped at both ends."""

    __slots__ = ("n", "x", "y")

    def __init__(self, x: Sequence[float], y: Sequence[float]) -> None:
        self.x = [float(v) for v in x]
        self.y = [float(v) for v in y]
        self.n = len(self.x)

    def __call__(self, x: float) -> float:
        xs = self.x
        if x <= xs[0]:
            return self.y[0]
        if x >= xs[-1]:
            return self.y[-1]
        i = bisect_right(xs, x)
        x0, x1 = xs[i - 1], xs[i]
        y0 = self.y[i - 1]
        return y0 + (self.y[i] - y0) * (x - x0) / (x1 - x0)


class Lut2:
    """Bilinear z(x, y) on a full grid, clamped to the axes."""

    __slots__ = ("x", "y", "z")

    def __init__(self, x: Sequence[float], y: Sequence[float], z) -> None:
        self.x = [float(v) for v in x]
        self.y = [float(v) for v in y]
        self.z = [[float(v) for v in row] for row in z]

    @staticmethod
    def _cell(axis: list[float], v: float) -> tuple[int, float]:
        if v <= axis[0]:
            return 0, 0.0
        if v >= axis[-1]:
            return len(axis) - 2, 1.0
        i = bisect_right(axis, v) - 1
        return i, (v - axis[i]) / (axis[i + 1] - axis[i])

    def __call__(self, x: float, y: float) -> float:
        i, fx = self._cell(self.x, x)
        j, fy = self._cell(self.y, y)
        z0, z1 = self.z[i], self.z[i + 1]
        a = z0[j] + (z0[j + 1] - z0[j]) * fy
        b = z1[j] + (z1[j + 1] - z1[j]) * fy
        return a + (b - a) * fx
