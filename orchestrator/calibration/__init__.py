"""Calibration: friction parameters fitted to measured data, ``frictwin calibrate FILE [-o DIR]``.

``definition`` reads a calibration file (``data/calibrations/*.toml``), ``data`` the measured
signals (a CSV file or an MCAP log) onto the simulation grid, ``simulator`` runs the FMU open loop
driven by the measured inputs (one instance, reset per evaluation), ``fit`` is the bounded
nonlinear least squares (scipy ``least_squares``) with standard errors and the identifiability
checks, ``report`` writes ``calibration.json``, ``report.md``, the fit figure and the twin
scenario, ``command`` is the command line.
"""
