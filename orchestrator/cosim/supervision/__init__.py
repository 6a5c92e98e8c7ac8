"""Watching a run: the crash guard, the hang watchdog, real-time pacing and live controls."""
