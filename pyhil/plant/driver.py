"""PI driver with integral anti-windup (paper eq. 1-3). Output: pedal in [-1, 1]."""

from __future__ import annotations


class PiDriver:
    def __init__(self, kp: float = 0.6, ki: float = 0.25, full_scale: float = 1.0, kff: float = 0.35) -> None:
        self.kp, self.ki, self.full_scale, self.kff = kp, ki, full_scale, kff
        self.integral = 0.0  # of the speed error, m/s * s

    def step(self, v_ref_mps: float, v_mps: float, a_ref_mps2: float, dt_s: float) -> float:
        """Acc = kp ve + lambda ki int(ve) (+ a feed-forward on the cycle's own
        acceleration, as a human driver reads the road ahead). lambda = 0 freezes the
        integral once |ki int| exceeds the pedal's full scale (eq. 3)."""
        ve = v_ref_mps - v_mps
        candidate = self.integral + ve * dt_s
        if abs(self.ki * candidate) <= self.full_scale:
            self.integral = candidate
        acc = self.kp * ve + self.ki * self.integral + self.kff * a_ref_mps2
        return max(-1.0, min(1.0, acc / self.full_scale))
