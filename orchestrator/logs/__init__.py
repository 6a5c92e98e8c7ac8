"""MCAP logs: their layout (``layout``), the file writer (``mcap_writer``, ``log_file``), the
recorder of a run (``recorder``), other tools' results as logs (``importers``), reading any MCAP
file (``source``, ``chunk_records``, ``payloads``, ``reader``, with ``signal_names``),
summaries and CSV (``summary``, ``csv_export``), comparisons (``alignment``, ``compare``) and
the recovery of unfinished logs (``recovery``)."""
