"""``frictwin run SCENARIO``: co-simulate one scenario into an MCAP log (paced and served live
with ``--realtime``/``--live``); the exit code says how the run ended."""

from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path

from orchestrator.commands import options
from orchestrator.errors import UserError
from orchestrator.files import output_file
from orchestrator.live import options as live_options
from orchestrator.paths import RESULTS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    options.add_scenario(parser, "log file (.mcap; default results/<scenario>.mcap)", required=False)
    parser.add_argument(
        "--step-timeout",
        type=float,
        metavar="SECONDS",
        help="declare an instance hung when one FMI call takes longer (the log is finished, exit 1)",
    )
    parser.add_argument(
        "--realtime",
        type=float,
        nargs="?",
        const=1.0,
        metavar="FACTOR",
        help="pace the run to the wall clock, FACTOR times real time (default 1); the pacing "
        "statistics are the last line and in the log's frictwin.result",
    )
    live_options.add_arguments(parser)  # --live, --live-tune, --live-origin
    parser.add_argument(
        "--encoding",
        choices=["json", "cdr"],
        default="json",
        help="message encoding of the log (default json); cdr: ROS 2 CDR with a ros2msg schema for "
        "every channel of Float64 scalars (about 3x faster to record; others stay json), read "
        "by Foxglove and by every frictwin command; --live serves the same",
    )
    options.add_no_compile(parser)
    options.add_no_unit_check(parser)
    _add_state_options(parser)


def _add_state_options(parser: argparse.ArgumentParser) -> None:
    """--save-state, --from-state, --save-state-every (``cosim.run.state``)."""
    parser.add_argument(
        "--save-state",
        metavar="FILE",
        help="write the whole execution state at the stop time (or where the run was interrupted) to FILE",
    )
    parser.add_argument(
        "--from-state",
        metavar="FILE",
        help="continue from a state --save-state wrote (same scenario; the log starts at the state's time)",
    )
    parser.add_argument(
        "--save-state-every",
        type=float,
        metavar="SECONDS",
        help="with --save-state: also keep the state of the run so far in FILE, every SECONDS of simulated time",
    )


def _state_options(args: argparse.Namespace) -> dict:
    if args.save_state_every is not None and not args.save_state:
        raise UserError("--save-state-every: needs --save-state FILE (where the last state is kept)")
    output_file(args.save_state, "--save-state", "state file")  # never over a folder, FIFO, device
    return {"from_state": args.from_state, "save_state": args.save_state, "save_every": args.save_state_every}


def run(args: argparse.Namespace) -> int:
    output_file(args.output, "-o", "log file")  # a regular file or nothing yet (not "", a FIFO, a device)
    options.apply_no_compile(args)
    out = Path(args.output) if args.output else RESULTS / f"{Path(args.scenario).stem}.mcap"
    if out.suffix != ".mcap":
        raise UserError(f"-o {out}: the log must be an .mcap file")
    if out.is_dir():
        raise UserError(f"-o {out}: is a folder, not a log file")
    timeout = args.step_timeout
    if timeout is not None and not 0 < timeout < math.inf:
        raise UserError(f"--step-timeout: expected a positive number of seconds, got {timeout!r}")
    from orchestrator.cosim.run import master
    from orchestrator.live.session import Watch
    from orchestrator.logs.recorder import McapRecorder
    from orchestrator.progress import Progress

    s = options.scenario(args)
    logging.getLogger(__name__).debug(
        "%s: %d instances, %s steps of %s s (%s); log %s (%s)",
        s.path or s.name,
        len(s.instances),
        s.n_steps,
        s.step_ns / 1e9,
        s.coupling,
        out,
        args.encoding,
    )
    state = _state_options(args)
    watch = Watch(s, args.realtime, args.live, tune=args.live_tune, origins=args.live_origin)  # pacing, live view
    if watch.server is not None:
        watch.server.encoding = args.encoding  # the live view serves the log's encoding
    try:
        recorder = McapRecorder(out, events=watch.events or bool(args.from_state), encoding=args.encoding)
        observers = [recorder, *watch.observers, Progress(Path(args.scenario).stem)]
        result = master.run(s, observers, step_timeout=timeout, **watch.options, **state)
    finally:
        watch.close()
    where = recorder.kept()
    for note in result.notes:  # e.g. variables a channel cannot hold
        print(f"frictwin: note: {note}", file=sys.stderr)
    if result.completed:
        print(f"completed in {result.wall_seconds:.2f} s: {where}")
    elif result.status.exit_code == 0:  # terminated: an FMU asked to stop, not an error
        print(f"{result.status} in {result.wall_seconds:.2f} s: {result.message}; {where}")
    else:
        print(f"frictwin: run {result.status}: {result.message}", file=sys.stderr)
        print(f"log kept: {where}", file=sys.stderr)
    if watch.paced:  # the pacing statistics are the last line
        sys.stderr.flush()
        print(watch.last_line(result))
    return result.status.exit_code
