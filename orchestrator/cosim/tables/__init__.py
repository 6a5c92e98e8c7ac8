"""Input tables: CSV files and MCAP topics read, typed, checked and sampled on the run's grid."""
