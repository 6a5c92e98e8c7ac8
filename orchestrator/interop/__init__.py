"""frictwin parts in other tools: SSP archives (``ssp_export``, ``ssp_import``, ``ssp_format``),
a scenario as one FMU (``container``), third-party engines running our archives (``engines``); and
other tools' FMUs checked on their own (``fmu_check``)."""
