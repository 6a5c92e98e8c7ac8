"""The live view of a run: a Foxglove WebSocket server that is an observer of the master.

``server.LiveServer`` serves the log's channels (same topics, JSON schemas and payloads) while
the run goes on, ``parameters.ParameterBridge`` makes every tunable parameter a Foxglove
parameter ``instance.variable`` (set values go to the master's run controls,
``orchestrator.cosim.supervision.controls``), ``session.run_watched`` wires both with the recorder and the
realtime pacing for ``frictwin run --live/--realtime``, and ``layout_file`` writes the shipped
Foxglove layout.
"""
