"""frictwin orchestrator: master algorithm, scenarios, recording and the command line."""
