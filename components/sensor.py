"""Position sensor: seeded Gaussian noise and quantisation, y = Q(x + σ n_k).

n_k is sample k of a counter-based generator seeded by `seed`, so every importer that steps
the FMU sees the same samples. quantum = 2π/1,024,000 models the facility's encoder.
"""

import sympy as sp

from components.core.declare import Component
from components.core.functions import gauss, quantize

COMPONENT = c = Component("Sensor", "Position sensor with seeded Gaussian noise and quantisation")
x = c.input("x", "", "True position")
noise_variance = c.parameter("noise_variance", 0.0, "", "Variance of the additive noise (0 = none)", min=0.0)
seed = c.parameter("seed", 1, "", "Seed of the noise generator", type="Integer")
quantum = c.parameter("quantum", 0.0, "", "Quantisation step (0 = none; encoder: 2*pi/1024000)", min=0.0)

draw = c.state("draw", 0, "", "Index of the current noise sample")
c.next(draw, draw + 1)
c.output("y", quantize(x + sp.sqrt(noise_variance) * gauss(seed, draw), quantum), "", "Measured position")
