"""Excitation signal: a sum of four sines, u = offset + Σ A_i sin(ω_i t + φ_i).

The rich input a calibration needs (docs/model-notes.md, "Synthetic rig"): several frequencies
between 3 and 25 rad/s move the pendulum through zero speed at different accelerations.
"""

import sympy as sp

from components.core.declare import Component

COMPONENT = c = Component("MultiSine", "Excitation signal: a sum of four sines", stop_time=20.0)
offset = c.parameter("offset", 0.0, "", "Constant offset (unit of the driven input)")
DEFAULTS = ((10.0, 3.0, 0.0), (8.0, 7.3, 0.4), (6.0, 13.1, 1.1), (5.0, 24.7, 2.3))
terms = []
for i, (a, w, phi) in enumerate(DEFAULTS, start=1):
    amplitude = c.parameter(f"A{i}", a, "", f"Amplitude of sine {i} (0: off)")
    omega = c.parameter(f"omega{i}", w, "rad/s", f"Angular frequency of sine {i}")
    phase = c.parameter(f"phi{i}", phi, "rad", f"Phase of sine {i}")
    terms.append(amplitude * sp.sin(omega * c.time + phase))
c.output("u", offset + sp.Add(*terms), "", "Signal value")
