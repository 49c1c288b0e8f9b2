#!/usr/bin/env python3
"""A quarter car over a bump, as an external model of suspension-opt (plain python3).

Reads params.json in its work directory ({"variables": {"k": ..., "c": ...}, ...}, or with
--batch {"candidates": [...]}), writes results.json: two objectives (rms body acceleration, m/s^2, and peak suspension
travel, m) and one constraint (peak tyre deflection at most 1.5 cm: grip = deflection - 0.015).
"""
import json, math

MS, MU, KT = 300.0, 40.0, 180e3          # sprung, unsprung mass (kg), tyre stiffness (N/m)
SPEED, H, L, DT, T_END = 10.0, 0.05, 2.0, 1e-3, 3.0   # m/s, bump height and length (m), s

def road(t):
    x = SPEED * t - 5.0                   # the bump starts 5 m ahead
    return H / 2 * (1 - math.cos(2 * math.pi * x / L)) if 0 <= x <= L else 0.0

def simulate(k, c):
    zs = vs = zu = vu = 0.0               # body and wheel: displacement (m), velocity (m/s)
    acc2 = travel = tyre = 0.0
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
        acc = f(t + DT, zs, vs, zu, vu)[1]   # a product, not ** 2: pow(x, 2) is not always x * x
        acc2 += acc * acc
        travel, tyre = max(travel, abs(zs - zu)), max(tyre, abs(zu - road(t + DT)))
    return {"objectives": {"comfort": math.sqrt(acc2 / steps), "travel": travel},
            "constraints": {"grip": tyre - 0.015}}

params = json.load(open("params.json"))
if "candidates" in params:                # --batch: one run for many designs
    out = {"results": [simulate(**c["variables"]) for c in params["candidates"]]}
else:
    out = simulate(**params["variables"])
json.dump(out, open("results.json", "w"))
