"""Sweeps and Monte Carlo ensembles on Dask (``frictwin sweep``): the sweep file
(``definitions``), its check against the arms' models (``probe``), the runs it expands to
(``points``), one run scored in memory (``memory_log``, ``worker``), the runs on a Dask
cluster (``execution``), ``results.csv``/``results.parquet`` (``results``), figures and
``report.md`` (``figures``, ``report``), the command line (``command``)."""
