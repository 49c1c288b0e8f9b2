"""The quarter car of model.py as a numpy function, for suspension_opt.Problem and serve:

    fn(X) -> (F, G), X: n x 2 (k, c); F: n x 2 (comfort, travel); G: n x 1 (grip)

The same physics, names and arithmetic in the same order as model.py, one design per array
element, so the two give the same bits for a design and can serve one run together.
"""
import math

import numpy as np

MS, MU, KT = 300.0, 40.0, 180e3          # sprung, unsprung mass (kg), tyre stiffness (N/m)
SPEED, H, L, DT, T_END = 10.0, 0.05, 2.0, 1e-3, 3.0   # m/s, bump height and length (m), s


def road(t):
    x = SPEED * t - 5.0                   # the bump starts 5 m ahead
    return H / 2 * (1 - math.cos(2 * math.pi * x / L)) if 0 <= x <= L else 0.0


def quarter_car(X):
    X = np.asarray(X, dtype=np.float64)
    k, c = X[:, 0], X[:, 1]
    zs, vs, zu, vu = (np.zeros(len(X)) for _ in range(4))   # body and wheel, every design at once
    acc2, travel, tyre = np.zeros(len(X)), np.zeros(len(X)), np.zeros(len(X))
    steps = int(T_END / DT)

    def f(t, zs, vs, zu, vu):
        fs = k * (zu - zs) + c * (vu - vs)        # suspension force on the body
        return vs, fs / MS, vu, (-fs - KT * (zu - road(t))) / MU
    for n in range(steps):
        t = n * DT
        k1 = f(t, zs, vs, zu, vu)
        k2 = f(t + DT / 2, *(s + DT / 2 * d for s, d in zip((zs, vs, zu, vu), k1)))
        k3 = f(t + DT / 2, *(s + DT / 2 * d for s, d in zip((zs, vs, zu, vu), k2)))
        k4 = f(t + DT, *(s + DT * d for s, d in zip((zs, vs, zu, vu), k3)))
        zs, vs, zu, vu = (s + DT / 6 * (a + 2 * b + 2 * e + g)
                          for s, a, b, e, g in zip((zs, vs, zu, vu), k1, k2, k3, k4))
        acc = f(t + DT, zs, vs, zu, vu)[1]
        acc2 += acc * acc
        travel, tyre = np.maximum(travel, np.abs(zs - zu)), np.maximum(tyre, np.abs(zu - road(t + DT)))
    return np.column_stack([np.sqrt(acc2 / steps), travel]), (tyre - 0.015)[:, None]
