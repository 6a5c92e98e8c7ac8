"""An observer that keeps every batch of a run: the tests' view of the recorded rows."""

from __future__ import annotations

import numpy as np

from orchestrator.cosim.run.observers import Observer


class Rows(Observer):
    """Every batch an observer receives, kept: ``times`` and ``values`` per batch, ``t_ns`` and
    ``all`` joined at the end, ``columns`` (instance -> [(variable, column)]) and ``info``."""

    def begin(self, info):
        self.times, self.values = [], []
        self.columns, self.info = info.columns, info

    def samples(self, times_ns, values):
        self.times.append(times_ns.copy())
        self.values.append(values.copy())

    def end(self, result):
        self.t_ns = np.concatenate(self.times) if self.times else np.empty(0, np.int64)
        self.all = np.concatenate(self.values) if self.values else np.empty((0, 0))
