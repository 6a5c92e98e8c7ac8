"""MCAP logs: their layout (``layout``), the file writer (``mcap_writer``, ``log_file``), the
recorder of a run (``recorder``), other tools' results as logs (``importers``), reading
(``reader``), summaries and CSV (``summary``, ``csv_export``), comparisons (``compare``)."""
