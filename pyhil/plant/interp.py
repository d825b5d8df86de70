"""Scalar table interpolation without numpy on the per-step path (numpy's per-call
overhead on scalars is larger than the whole lookup)."""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence
from itertools import pairwise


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
    """Bilinear z(x, y) on a full grid, clamped to the axes. Evenly spaced axes (all the
    machine maps) are indexed by arithmetic instead of a search."""

    __slots__ = ("_kx", "_ky", "_nx", "_ny", "_uniform", "_x0", "_y0", "x", "y", "z")

    def __init__(self, x: Sequence[float], y: Sequence[float], z) -> None:
        self.x = [float(v) for v in x]
        self.y = [float(v) for v in y]
        self.z = [[float(v) for v in row] for row in z]
        self._nx, self._ny = len(self.x) - 2, len(self.y) - 2
        self._x0, self._y0 = self.x[0], self.y[0]
        self._kx = (len(self.x) - 1) / (self.x[-1] - self.x[0])
        self._ky = (len(self.y) - 1) / (self.y[-1] - self.y[0])
        self._uniform = self._even(self.x) and self._even(self.y)

    @staticmethod
    def _even(axis: list[float]) -> bool:
        step = (axis[-1] - axis[0]) / (len(axis) - 1)
        return all(abs((b - a) - step) <= 1e-9 * abs(step) for a, b in pairwise(axis))

    @staticmethod
    def _cell(axis: list[float], v: float) -> tuple[int, float]:
        if v <= axis[0]:
            return 0, 0.0
        if v >= axis[-1]:
            return len(axis) - 2, 1.0
        i = bisect_right(axis, v) - 1
        return i, (v - axis[i]) / (axis[i + 1] - axis[i])

    def __call__(self, x: float, y: float) -> float:
        if self._uniform:
            u = (x - self._x0) * self._kx
            if u <= 0.0:
                i, fx = 0, 0.0
            else:
                i = int(u)
                if i > self._nx:
                    i, fx = self._nx, 1.0
                else:
                    fx = u - i
            w = (y - self._y0) * self._ky
            if w <= 0.0:
                j, fy = 0, 0.0
            else:
                j = int(w)
                if j > self._ny:
                    j, fy = self._ny, 1.0
                else:
                    fy = w - j
        else:
            i, fx = self._cell(self.x, x)
            j, fy = self._cell(self.y, y)
        z0, z1 = self.z[i], self.z[i + 1]
        a = z0[j] + (z0[j + 1] - z0[j]) * fy
        b = z1[j] + (z1[j + 1] - z1[j]) * fy
        return a + (b - a) * fx
