"""A log summarised for people: what ``frictwin logs info`` prints."""

from __future__ import annotations

from orchestrator.logs.reader import Log


def info(log: Log) -> str:
    """A human-readable summary of a log."""
    run = log.run
    lines = [f"{log.path}", f"  status    {log.status}" + ("" if log.finished else " — file not finished"
                                                              + (f" ({log.problem})" if log.problem else ""))]
    if log.result.get("message"):
        lines.append(f"  message   {log.result['message']}")
    if run:
        lines.append(f"  scenario  {run.get('scenario', '?')} ({run.get('scenario_file', '')})")
        lines.append(f"  run       step {run.get('step_size')} s, stop {run.get('stop_time')} s, "
                     f"coupling {run.get('coupling')}, seed {run.get('seed')}, "
                     f"frictwin {run.get('frictwin_version')}")
        for inst in filter(None, run.get("instances", "").split(",")):
            lines.append(f"  instance  {inst}: {run.get(f'{inst}.model')} "
                         f"(FMI {run.get(f'{inst}.fmi_version')}) {run.get(f'{inst}.path')}")
    for topic in log.topics.values():
        span = (f"{topic.times_ns[0] / 1e9:g} .. {topic.times_ns[-1] / 1e9:g} s" if len(topic.times_ns)
                else "empty")
        lines.append(f"  topic     {topic.name}: {len(topic.times_ns)} messages, {span}, "
                     f"fields {', '.join(topic.fields)}")
    for a in log.attachments:
        lines.append(f"  attached  {a.name} ({a.media_type}, {len(a.data)} bytes)")
    return "\n".join(lines)
