"""The yardstick of ``benchmarks/cli_speed.py``: the paper's 40 s round-rectangle run (ASMDC,
changed + disturbed) written as the naive scalar loop a student would write with numpy and
``math``, nothing compiled. It is run as a whole process, like ``wmrlab run``, and prints its
final position error so the two can be checked to simulate the same thing.

The model and laws are the platform's (the same reference, gains and conditions as
``wmrlab run paper-round-rectangle --controller asmdc --condition disturbed``): Kanayama law,
ASMDC with the paper's adaptation law, plant nu' = E tau + d, explicit Euler at 1 kHz, the
disturbance drawn uniformly in [-8, 8] per component and held for 50 ms from 25 s.

    python benchmarks/naive_loop.py
"""

from __future__ import annotations

import math

import numpy as np


def reference(t: float):
    """Round rectangle: every 10 s a 90 deg arc at 0.785 m/s, 0.5 rad/s, then 1 m/s straight.
    Returns (x_r, y_r, theta_r, v_r, w_r), integrated in closed form per segment."""
    x, y, th = 0.0, 1.627, 0.0
    arc = math.pi
    n, tau = divmod(t, 10.0)
    for _ in range(int(n)):
        x, y, th = _arc(x, y, th, 0.785, 0.5, arc)
        x, y, th = _arc(x, y, th, 1.0, 0.0, 10.0 - arc)
    if tau <= arc:
        x, y, th = _arc(x, y, th, 0.785, 0.5, tau)
        return x, y, th, 0.785, 0.5
    x, y, th = _arc(x, y, th, 0.785, 0.5, arc)
    x, y, th = _arc(x, y, th, 1.0, 0.0, tau - arc)
    return x, y, th, 1.0, 0.0


def _arc(x, y, th, v, w, dt):
    if w == 0.0:
        return x + v * dt * math.cos(th), y + v * dt * math.sin(th), th
    th1 = th + w * dt
    return (
        x + v / w * (math.sin(th1) - math.sin(th)),
        y - v / w * (math.cos(th1) - math.cos(th)),
        th1,
    )


def main() -> None:
    rng = np.random.default_rng(0)
    dt, T = 0.001, 40.0
    r, R = 0.03, 0.15
    m_nom, I_nom = 4.0, 2.5
    k1, k2, k3, beta, eps = 2.0, 4.0, 3.0, 5.0, 0.05
    rho = np.array([50.0, 50.0])
    c = np.array([2.0, 2.0])
    E_inv = (r / 2) * np.array([[m_nom, I_nom / R], [m_nom, -I_nom / R]])
    q = np.array([2.0, 1.0, math.pi])
    nu = np.zeros(2)
    integ = np.zeros(2)
    prev_nu_c = None
    d = np.zeros(2)
    for k in range(int(T / dt)):
        t = k * dt
        m, I = (6.0, 5.0) if t >= 15.0 else (m_nom, I_nom)
        xr, yr, thr, vr, wr = reference(t)
        dx, dy = xr - q[0], yr - q[1]
        e1 = math.cos(q[2]) * dx + math.sin(q[2]) * dy
        e2 = -math.sin(q[2]) * dx + math.cos(q[2]) * dy
        e3 = math.atan2(math.sin(thr - q[2]), math.cos(thr - q[2]))
        nu_c = np.array([vr * math.cos(e3) + k1 * e1, wr + k2 * vr * e2 + k3 * vr * math.sin(e3)])
        dnu_c = np.zeros(2) if prev_nu_c is None else (nu_c - prev_nu_c) / dt
        prev_nu_c = nu_c
        e_c = nu_c - nu
        integ = integ + e_c * dt
        S = e_c + beta * integ
        sat = np.clip(S / eps, -1.0, 1.0)
        c = c + rho * S * sat * dt
        tau = E_inv @ (dnu_c + beta * e_c + c * sat)
        if t >= 25.0 and k % 50 == 0:
            d = rng.uniform(-8.0, 8.0, size=2)
        E = (1 / r) * np.array([[1 / m, 1 / m], [R / I, -R / I]])
        nu_dot = E @ tau + (d if t >= 25.0 else 0.0)
        q = q + dt * np.array([nu[0] * math.cos(q[2]), nu[0] * math.sin(q[2]), nu[1]])
        nu = nu + dt * nu_dot
    xr, yr, *_ = reference(T)
    print(
        f"naive loop: final position error {1000 * math.hypot(xr - q[0], yr - q[1]):.2f} mm, "
        f"c = ({c[0]:.2f}, {c[1]:.2f})"
    )


if __name__ == "__main__":
    main()
