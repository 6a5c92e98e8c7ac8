"""The table FMU: an input table as an FMI 2.0 / 3.0 co-simulation FMU (``builder``), from the
C sources here (``ft_table.c`` reads and samples the table as ``orchestrator.cosim.tables.table``
does; ``ft_fmi2.c``, ``ft_fmi3.c`` the FMI interfaces)."""
