"""The paper's studies: definitions (``definitions``), running them (``runner``), their metrics,
figures and reports (``metrics``, ``figures``, ``report``), the command line (``command``)."""
