"""Model Exchange FMUs as co-simulation slaves: CVODE between communication points."""
