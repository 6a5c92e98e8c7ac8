"""The commands of ``frictwin``, a module each with the same contract: ``add_arguments(parser)``
adds its options, ``run(args)`` does it and returns the exit code. ``orchestrator.cli`` names them
in its table and imports one only when it runs or its help is asked, so a module here imports
at its top only what its options need; the rest is imported inside ``run``."""
