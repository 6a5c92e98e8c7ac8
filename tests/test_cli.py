"""The command line as a user meets it: bad input, interrupted and killed runs, logs, compare."""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from orchestrator import cli, load_scenario
from orchestrator.calibration import definition as calibration_definition
from orchestrator.definitions import Shipped
from orchestrator.errors import UserError
from orchestrator.logs.reader import read_log
from orchestrator.paths import DATA_DIR, FMU_DIR, ROOT, SCENARIO_DIR
from orchestrator.studies import definitions as study_definitions
from orchestrator.sweeps import definitions as sweep_definitions

T1 = SCENARIO_DIR / "t1-sine-ii.toml"
T2 = SCENARIO_DIR / "t2-tracking-ii.toml"


def frictwin(*args, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "orchestrator", *map(str, args)], capture_output=True, text=True, cwd=ROOT, **kw
    )


def write(tmp: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


BASE = T1.read_text()


def bad_inputs(tmp: Path) -> list[tuple[list, str]]:
    """(arguments, text the one-line message must contain)."""
    not_zip = write(tmp, "not a zip", "broken.fmu")
    binary = tmp / "binary.toml"
    binary.write_bytes(b"\x89MCAP0\r\n")
    future = tmp / "future.fmu"
    with zipfile.ZipFile(future, "w") as zf:
        zf.writestr(
            "modelDescription.xml",
            '<?xml version="1.0"?><fmiModelDescription fmiVersion="4.0" '
            'modelName="Next" instantiationToken="{x}"><ModelVariables/></fmiModelDescription>',
        )
    return [
        ([tmp / "missing.toml"], "missing.toml: no such scenario file"),
        ([binary], "binary.toml: not a text file"),
        (
            [write(tmp, BASE.replace("stop_time = 40.0", "stop_time == 40.0"), "syntax.toml")],
            "syntax.toml: TOML syntax error",
        ),
        (
            [write(tmp, BASE.replace('"source.u -> plant.u"', '"sourse.u -> plant.u"'), "inst.toml")],
            "inst.toml: connections[0]: unknown instance 'sourse'",
        ),
        (
            [write(tmp, BASE.replace('"plant.x1 -> sensor.x"', '"plant.x9 -> sensor.x"'), "var.toml")],
            "var.toml: connections[1]: plant (Pendulum) has no output 'x9' (outputs: x1, x2, u_applied)",
        ),
        (
            [write(tmp, BASE.replace('"source.u -> plant.u"', '"source.u -> plant.x1"'), "caus.toml")],
            "caus.toml: connections[0]: plant (Pendulum) has no input 'x1'",
        ),
        (
            [write(tmp, BASE.replace("kind = 0,", "kind = 0.5,"), "int.toml")],
            "int.toml: instances.source.parameters.kind: kind is an integer parameter, got 0.5",
        ),
        (
            [write(tmp, BASE.replace("A = 25.0", 'A = "big"'), "type.toml")],
            "type.toml: instances.source.parameters.A: expected a number, got 'big'",
        ),
        (
            [
                write(
                    tmp,
                    BASE.replace("vartheta = 50.0 }\n\n[instances.sensor]", "vartheta9 = 50.0 }\n\n[instances.sensor]"),
                    "param.toml",
                )
            ],
            "param.toml: instances.plant.parameters.vartheta9: Pendulum has no parameter",
        ),
        (
            [write(tmp, BASE.replace('model = "Pendulum"', 'model = "Pendulun"'), "model.toml")],
            "model.toml: instances.plant.model: unknown model 'Pendulun'",
        ),
        (
            [write(tmp, BASE.replace('model = "Pendulum"', f'fmu = "{not_zip}"'), "zip.toml")],
            "zip.toml: instances.plant.fmu: " + str(not_zip) + " is not an FMU (not a zip archive)",
        ),
        (
            [write(tmp, BASE.replace('model = "Pendulum"', f'fmu = "{future}"'), "fmi4.toml")],
            "fmi4.toml: instances.plant.fmu: " + str(future) + " has FMI version 4.0",
        ),
        ([write(tmp, BASE.replace("step = 0.001", "step = -0.001"), "step.toml")], "step.toml: step: must be positive"),
        (
            [write(tmp, BASE.replace("stop_time = 40.0", "stop_time = 0.0"), "stop.toml")],
            "stop.toml: stop_time: 0.0 s is not after the start",
        ),
        ([T1, "--step", "-0.001"], "--step: must be positive"),
        ([T1, "--stop-time", "-1"], "--stop-time: -1.0 s is not after the start"),
        ([T1, "--set", "plantt.vartheta=3"], "--set 'plantt.vartheta=3': unknown instance 'plantt'"),
        ([T1, "--set", "plant.vartheta"], "--set 'plant.vartheta': expected instance.variable=value"),
        ([T1, "--set", "plant.vartheta=abc"], "--set 'plant.vartheta=abc': 'abc' is not a number"),
        (
            [
                write(
                    tmp,
                    BASE.replace('"source.u -> observer.u",', '"source.u -> observer.u", "sensor.y -> sensor.x",')
                    .replace('"plant.x1 -> sensor.x",', "")
                    .replace("step = 0.001", "step = 0.001\nloop_iterations = 0"),
                    "loop.toml",
                )
            ],
            "loop.toml: loop_iterations: expected a positive integer, got 0",
        ),
        (
            [
                write(
                    tmp,
                    BASE.replace('"sensor.y -> observer.y",', '"sensor.y -> observer.y", "plant.x2 -> observer.y",'),
                    "twice.toml",
                )
            ],
            "twice.toml: connections[3]: observer.y is already connected by connections[2]",
        ),
    ]


def test_every_bad_input_is_one_line_and_exit_code_2(tmp_path):
    for args, expected in bad_inputs(tmp_path):
        proc = frictwin("run", *args, "-o", tmp_path / "out.mcap")
        assert proc.returncode == 2, (args, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
        assert lines[0].startswith("frictwin: error: "), lines[0]
        assert expected in lines[0], (expected, lines[0])
        assert not (tmp_path / "out.mcap").exists()


@pytest.mark.parametrize(
    "args, expected",
    [
        (["run", T1, "--encoding", "xml"], "argument --encoding: invalid choice: 'xml'"),
        (["run"], "the following arguments are required: scenario (see 'frictwin run --help')"),
        (["run", T1, "--stop-time", "abc"], "argument --stop-time: invalid float value: 'abc'"),
        (["bogus"], "argument COMMAND: invalid choice: 'bogus'"),
        (["logs"], "the following arguments are required: ACTION (see 'frictwin logs --help')"),
    ],
)
def test_a_usage_mistake_is_one_line_too(args, expected):
    """argparse's mistakes as ours: one line (no usage block before it), exit code 2."""
    proc = frictwin(*args)
    lines = proc.stderr.splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith("frictwin: error: "), proc.stderr
    assert expected in lines[0]


def test_a_log_reads_back_with_the_mcap_library_alone(tmp_path):
    out = tmp_path / "t1.mcap"
    proc = frictwin("run", T1, "-o", out, "--stop-time", "2")
    assert proc.returncode == 0, proc.stderr
    assert "\r" not in proc.stderr  # no progress bar when not on a terminal
    from fmpy import read_model_description

    with open(out, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == {"/source", "/plant", "/sensor", "/observer"}
        for c in channels.values():
            assert c.message_encoding == "json"
            schema = summary.schemas[c.schema_id]
            assert schema.encoding == "jsonschema"
            props = json.loads(schema.data)["properties"]
            assert all(p["type"] == "number" for p in props.values())
        assert all(n == 2001 for n in summary.statistics.channel_message_counts.values())
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        run = meta["frictwin.run"]
        assert (run["scenario"], run["step_size"], run["stop_time"], run["seed"]) == ("t1-sine-ii", "0.001", "2.0", "1")
        assert run["frictwin_version"]
        for inst, model in [("plant", "Pendulum"), ("observer", "IIObserverPendulum")]:
            fmu = FMU_DIR / "fmi2" / f"{model}.fmu"
            assert run[f"{inst}.path"] == str(fmu) and run[f"{inst}.fmi_version"] == "2.0"
            assert run[f"{inst}.token"] == read_model_description(fmu).guid
        assert meta["frictwin.result"]["status"] == "completed"
        [attachment] = list(reader.iter_attachments())
        assert attachment.name == "t1-sine-ii.toml" and attachment.data == T1.read_bytes()
        last = {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            body = json.loads(message.data)
            assert message.log_time == message.publish_time == round(body["t"] * 1e9)
            assert set(body) == set(json.loads(schema.data)["properties"])
            last[channel.topic] = body
        assert last["/observer"]["t"] == 2.0


@pytest.fixture
def start_long_run():
    """Starts ``frictwin run`` of T2 for 600 s; a run still going when the test ends is killed."""
    procs: list[subprocess.Popen] = []

    def start(out: Path) -> subprocess.Popen:
        procs.append(
            subprocess.Popen(
                [sys.executable, "-m", "orchestrator", "run", str(T2), "-o", str(out), "--stop-time", "600"],
                cwd=ROOT,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
        )
        return procs[-1]

    yield start
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()


def _wait_for_chunks(proc: subprocess.Popen, part: Path, size: int = 400_000, timeout: float = 60) -> None:
    deadline = time.time() + timeout
    while not (part.exists() and part.stat().st_size > size):
        assert proc.poll() is None, f"the run ended early (exit code {proc.returncode}): {proc.communicate()[1]}"
        assert time.time() < deadline, "the run wrote nothing"
        time.sleep(0.05)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_finishes_the_log_properly(tmp_path, sig, start_long_run):
    out = tmp_path / "t2.mcap"
    proc = start_long_run(out)
    _wait_for_chunks(proc, out.with_name("t2.mcap.part"))
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "log kept" in err
    assert out.exists() and not out.with_name("t2.mcap.part").exists()
    with open(out, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert {m.name: m.metadata for m in reader.iter_metadata()}["frictwin.result"]["status"] == "interrupted"
        count = reader.get_summary().statistics.message_count
    log = read_log(out)
    assert log.finished and count == 5 * len(log.topic("plant").times_ns) > 5 * 1000


def test_a_killed_run_loses_at_most_one_second(tmp_path, start_long_run):
    """SIGKILL: no chance to finish. The .part file still holds every completed second, and
    those samples are exactly the ones a complete run produces."""
    out = tmp_path / "t2.mcap"
    proc = start_long_run(out)
    part = out.with_name("t2.mcap.part")
    _wait_for_chunks(proc, part, 900_000)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    log = read_log(part)
    assert not log.finished and log.status.startswith("incomplete")
    plant = log.topic("plant")
    n = len(plant.times_ns)
    assert n >= 2000 and n % 1000 == 0  # whole flushed seconds only
    full = tmp_path / "full.mcap"
    assert frictwin("run", T2, "-o", full, "--stop-time", str(n / 1000)).returncode == 0
    reference = read_log(full).topic("plant")
    assert np.array_equal(plant["x1"], reference["x1"][:n])


def test_every_simulated_second_is_on_disk_before_the_next(tmp_path):
    from orchestrator.cosim.run import scenario as sc
    from orchestrator.cosim.run.master import Observer, run
    from orchestrator.logs.recorder import McapRecorder

    out = tmp_path / "t1.mcap"
    seen = []

    class Peek(Observer):  # runs after the recorder: reads the unfinished file from disk
        def samples(self, times_ns, values):
            seen.append((int(times_ns[-1]), len(read_log(out.with_name("t1.mcap.part")).topic("plant").times_ns)))

    s = sc.load(T1)
    s.stop_ns = 5 * 10**9
    assert run(s, [McapRecorder(out), Peek()]).completed
    assert [count for _, count in seen] == [1000, 2000, 3000, 4000, 5000, 5001]


def _noisy_scenario(tmp: Path) -> Path:
    return write(
        tmp,
        (SCENARIO_DIR / "hydro-1-ii.toml")
        .read_text()
        .replace('"plant.x1 -> sensor.x",', '{ from = "plant.x1", to = "sensor.x", noise_variance = 1e-4 },'),
        "noisy.toml",
    )


def test_same_seed_same_log_other_seed_other_log(tmp_path):
    scenario = _noisy_scenario(tmp_path)
    for name, seed in [("a", 3), ("b", 3), ("c", 4)]:
        assert frictwin("run", scenario, "-o", tmp_path / f"{name}.mcap", "--seed", seed).returncode == 0
    a, b, c = (read_log(tmp_path / f"{n}.mcap") for n in "abc")
    for topic in a.topics:
        for field in a.topics[topic].fields:
            assert np.array_equal(a.topics[topic][field], b.topics[topic][field])
    assert not np.array_equal(a.topic("sensor")["y"], c.topic("sensor")["y"])
    assert a.run["seed"] == "3" and c.run["seed"] == "4"


def test_compare_logs_info_and_csv_export(tmp_path):
    scenario = _noisy_scenario(tmp_path)
    for name, seed in [("a", 1), ("b", 1), ("c", 2)]:
        assert frictwin("run", scenario, "-o", tmp_path / f"{name}.mcap", "--seed", seed).returncode == 0
    same = frictwin("compare", tmp_path / "a.mcap", tmp_path / "b.mcap")
    assert same.returncode == 0 and "observer.x2_hat" in same.stdout
    plot = tmp_path / "diff.png"
    other = frictwin(
        "compare", tmp_path / "a.mcap", tmp_path / "c.mcap", "--signals", "sensor.y", "plant.x1", "--plot", plot
    )
    assert other.returncode == 1 and "ABOVE TOLERANCE" in other.stdout
    rows = {line.split()[0]: line for line in other.stdout.splitlines()[1:]}
    assert rows["plant.x1"].endswith("ok") and "ABOVE" in rows["sensor.y"]
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    missing = frictwin("compare", tmp_path / "a.mcap", tmp_path / "c.mcap", "--signals", "plant.x7")
    assert missing.returncode == 2 and "topic /plant has no field 'x7'" in missing.stderr
    info = frictwin("logs", "info", tmp_path / "a.mcap")
    assert info.returncode == 0 and "status    completed" in info.stdout and "/observer: 2001 messages" in info.stdout
    export = frictwin("logs", "export", tmp_path / "a.mcap", "--csv", tmp_path / "csv")
    assert export.returncode == 0
    lines = (tmp_path / "csv" / "observer.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[0] == "t [s]" and "x2_hat [m/s]" in header and len(lines) == 2002
    log = read_log(tmp_path / "a.mcap")
    assert float(lines[-1].split(",")[header.index("x2_hat [m/s]")]) == log.topic("observer")["x2_hat"][-1]


def test_an_output_that_cannot_be_written_is_a_user_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    proc = frictwin("run", T1, "-o", blocker / "sub" / "out.mcap", "--stop-time", "1")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().startswith(f"frictwin: error: {blocker}")


def test_a_reader_that_leaves_early_gets_no_error_message(tmp_path):
    """``frictwin logs info X | head -1``: the pipe closed before we wrote; the exit code of a
    command killed by SIGPIPE, nothing on stderr."""
    assert frictwin("run", T1, "-o", tmp_path / "a.mcap", "--stop-time", "1").returncode == 0
    proc = subprocess.Popen(
        [sys.executable, "-m", "orchestrator", "logs", "info", tmp_path / "a.mcap"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    proc.stdout.close()
    err = proc.stderr.read()
    assert proc.wait() == 141 and err == b""


@pytest.mark.parametrize("command", [["logs", "info", "nope.mcap"], ["compare", "nope.mcap", "nope2.mcap"]])
def test_missing_logs_are_user_errors(command):
    proc = frictwin(*command)
    assert proc.returncode == 2 and "nope.mcap: no such log file" in proc.stderr


# -- shipped definitions by name, the command table, the observer base -------------------------


def test_a_shipped_scenario_runs_by_name_from_another_folder(tmp_path):
    out = tmp_path / "t2.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "orchestrator", "run", "t2-tracking-ii", "--stop-time", "0.1", "-o", out],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    log = read_log(out)
    assert log.run["scenario_file"] == str(T2) and len(log.topic("plant").times_ns) == 101


def _shipped(kind: str) -> list[str]:
    return sorted(p.stem for p in (DATA_DIR / kind).glob("*.toml") if not p.stem.endswith("-data"))


@pytest.mark.parametrize("kind", ["studies", "sweeps", "calibrations", "scenarios"])
def test_every_kind_is_found_by_name_and_an_unknown_name_lists_the_shipped_ones(kind):
    load, what = {
        "studies": (study_definitions.load, "study"),
        "sweeps": (sweep_definitions.load, "sweep"),
        "calibrations": (calibration_definition.load, "calibration"),
        "scenarios": (load_scenario, "scenario"),
    }[kind]
    names = _shipped(kind)
    assert len(names) >= 4
    assert Path(load(names[0]).path) == (DATA_DIR / kind / f"{names[0]}.toml").resolve()
    with pytest.raises(UserError) as err:
        load("no-such-name")
    message = str(err.value)
    assert message.startswith(f"{what} 'no-such-name': no such {what} (shipped: ")
    assert all(name in message for name in names) and "-data" not in message and "\n" not in message


@pytest.mark.parametrize("command", ["run", "study", "sweep", "calibrate"])
def test_a_path_that_does_not_exist_is_one_line_naming_it(tmp_path, command):
    missing = tmp_path / "nowhere" / "missing.toml"
    proc = frictwin(command, missing)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith(f"frictwin: error: {missing}: no such ") and "file" in proc.stderr


def test_a_folder_named_like_a_study_is_not_taken_for_it(tmp_path, monkeypatch):
    """``frictwin study t1-sine -o .`` leaves a folder t1-sine/ here: the name still means the study."""
    (tmp_path / "t1-sine").mkdir()
    monkeypatch.chdir(tmp_path)
    assert study_definitions.load("t1-sine").path == DATA_DIR / "studies" / "t1-sine.toml"
    assert Shipped("x", tmp_path).is_name("t1-sine") and not Shipped("x", tmp_path, folders=True).is_name("t1-sine")
    assert not Shipped("x", tmp_path).is_name("sub/t1-sine") and not Shipped("x", tmp_path).is_name("T.TOML")


def test_every_command_of_the_table_has_the_same_contract():
    for name in cli.COMMANDS:
        module = cli.command_module(name)
        assert callable(module.add_arguments) and callable(module.run), name
        parser = argparse.ArgumentParser(prog=f"frictwin {name}")
        module.add_arguments(parser)  # its options, without error


PROBE = """
import sys
from orchestrator import cli
try:
    cli.main(sys.argv[1:])
except SystemExit:
    pass
print("loaded:", ",".join(sorted(m for m in sys.modules if m.startswith("orchestrator.commands."))))
"""


@pytest.mark.parametrize(
    "argv, loaded",
    [(["--help"], ""), (["run", "--help"], "orchestrator.commands.options,orchestrator.commands.run")],
)
def test_a_command_module_is_imported_only_for_its_command(argv, loaded):
    done = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, cwd=ROOT)
    assert done.stdout.splitlines()[-1] == f"loaded: {loaded}", done.stdout


def test_an_observer_that_overrides_nothing_works_in_a_run(tmp_path):
    """The base Observer's hooks, all called (a parameter change included), change nothing."""
    from orchestrator.cosim.run import scenario as sc
    from orchestrator.cosim.run.master import Observer, run
    from orchestrator.cosim.supervision.controls import RunControls
    from orchestrator.logs.recorder import McapRecorder

    class Ask(Observer):  # asks for a change during the first batch (up to 0.999 s): made at 1 s
        def __init__(self, controls):
            self.controls = controls

        def samples(self, times_ns, values):
            if times_ns[0] == 0:
                self.controls.request("controller.kp", 2000.0)

    logs = []
    for extra in ([], [Observer()]):
        s = sc.load(T2)
        s.stop_ns = 2 * 10**9
        controls = RunControls()
        logs.append(tmp_path / f"{len(extra)}.mcap")
        observers = [McapRecorder(logs[-1], events=True), Ask(controls), *extra]
        assert run(s, observers, controls=controls).completed
    a, b = (read_log(p) for p in logs)
    assert list(a.topics["/frictwin/events"].times_ns) == [10**9]
    for topic in a.topics:
        for field in a.topics[topic].fields:
            assert np.array_equal(a.topics[topic][field], b.topics[topic][field]), (topic, field)


# -- batch-friendly output: progress lines off a terminal, -q, -v ---------------------------------

LINE = re.compile(
    r"(?P<desc>[\w-]+): (?P<n>\d+)/(?P<total>\d+) (?P<unit>.+?) \((?P<pct>\d+) %\), (?P<elapsed>\d\d:\d\d) elapsed"
    r"(, (?P<remaining>\d\d:\d\d) remaining)?(; (?P<postfix>.*))?"
)


def test_a_run_in_a_pipe_prints_progress_lines_and_q_silences_them(tmp_path):
    """stderr a pipe: a line every FRICTWIN_PROGRESS_SECONDS (done/total, elapsed, remaining), no
    bar; -q: none, the summary stays; the log is the same either way."""
    env = {**os.environ, "FRICTWIN_PROGRESS_SECONDS": "0.15"}
    args = ["run", T2, "--stop-time", "3", "--realtime", "4"]
    loud = frictwin(*args, "-o", tmp_path / "a.mcap", env=env)
    assert loud.returncode == 0, loud.stderr
    lines = loud.stderr.splitlines()
    found = [LINE.fullmatch(line) for line in lines]
    assert len(lines) >= 3 and all(found) and "\r" not in loud.stderr, loud.stderr
    done = [int(m["n"]) for m in found]
    assert done == sorted(done) and done[0] < 3 and {m["total"] for m in found} == {"3"}
    assert {m["desc"] for m in found} == {"t2-tracking-ii"} and {m["unit"] for m in found} == {"s simulated"}
    assert all(m["remaining"] for m in found if int(m["n"]) > 0)
    quiet = frictwin(*args, "-o", tmp_path / "b.mcap", "-q", env=env)
    assert quiet.returncode == 0 and quiet.stderr.startswith("realtime") is False
    assert not any(LINE.fullmatch(line) for line in quiet.stderr.splitlines()), quiet.stderr
    assert quiet.stdout.startswith("completed in ") and "realtime 4x" in quiet.stdout
    a, b = read_log(tmp_path / "a.mcap"), read_log(tmp_path / "b.mcap")
    assert np.array_equal(a.signal("plant.x1")[1], b.signal("plant.x1")[1])


def test_a_study_in_a_pipe_counts_its_tasks(tmp_path):
    env = {**os.environ, "FRICTWIN_PROGRESS_SECONDS": "0.2"}
    proc = frictwin("study", "t1-sine", "-o", tmp_path, "--stop-time", "2", "--jobs", "1", env=env)
    assert proc.returncode == 0, proc.stderr
    found = [LINE.fullmatch(line) for line in proc.stderr.splitlines()]
    assert found and all(found), proc.stderr
    assert {m["desc"] for m in found} == {"study"} and {m["unit"] for m in found} == {"tasks"}
    assert all(m["postfix"].startswith("t1-sine/") for m in found if int(m["n"]) > 0)  # the last task done
    runs, figures = len(study_definitions.load("t1-sine").runs), len(study_definitions.load("t1-sine").all_figures())
    assert {int(m["total"]) for m in found} == {runs + figures}


CALIBRATION_LINE = re.compile(
    r"calibrate stribeck-rig-330: (?P<n>\d+) simulations?, \d\d:\d\d elapsed; cost (?P<cost>[\d.e+-]+)"
)


@pytest.mark.slow
def test_a_calibration_in_a_pipe_counts_its_simulations(tmp_path):
    """No total is known: the count of simulations and the best cost so far, which only falls."""
    env = {**os.environ, "FRICTWIN_PROGRESS_SECONDS": "0.3"}
    proc = frictwin("calibrate", "stribeck-rig-330", "-o", tmp_path, env=env)
    assert proc.returncode == 0, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if not line.startswith("frictwin: warning: ")]
    found = [CALIBRATION_LINE.fullmatch(line) for line in lines]
    assert len(found) >= 2 and all(found), proc.stderr
    counts, costs = [int(m["n"]) for m in found], [float(m["cost"]) for m in found]
    assert counts == sorted(counts) and costs == sorted(costs, reverse=True)
    assert counts[-1] <= int(re.search(r"; (\d+) simulations \(nfev", proc.stdout)[1])  # the summary's count


def test_v_adds_the_debug_log_on_stderr(tmp_path):
    proc = frictwin("-v", "run", T2, "--stop-time", "0.5", "-o", tmp_path / "a.mcap")
    assert proc.returncode == 0
    debug = [line for line in proc.stderr.splitlines() if line.startswith("frictwin: DEBUG ")]
    assert len(debug) == len(proc.stderr.splitlines()) >= 3, proc.stderr
    assert "orchestrator.cosim.run.loop: stepping: " in proc.stderr
    assert debug[-1].endswith("orchestrator.cli: run ended in " + debug[-1].split(" ended in ")[1])
    assert "exit code 0" in debug[-1]
    plain = frictwin("run", T2, "--stop-time", "0.5", "-o", tmp_path / "b.mcap")
    assert plain.returncode == 0 and plain.stderr == "", plain.stderr


def test_progress_lines_as_tqdm_bars_have_them(capsys, monkeypatch):
    """``Lines`` in-process: a line once an interval passed and the count moved, a heartbeat when
    it did not, none before the first interval or after close; its write() stays with -q."""
    from orchestrator import progress

    monkeypatch.setenv("FRICTWIN_PROGRESS_SECONDS", "0.05")
    with progress.counter("calibrate c", "simulation") as bar:  # no total: no percentage, no remaining
        bar.update()
        bar.set_postfix_str("cost 1.5")
        time.sleep(0.08)
    first = capsys.readouterr().err.splitlines()
    assert first and first[0] == "calibrate c: 1 simulation, 00:00 elapsed; cost 1.5", first
    bar = progress.counter("x", "run", 4)
    time.sleep(0.05 * (progress.HEARTBEAT + 1.5))  # nothing moved: one heartbeat line
    bar.close()
    time.sleep(0.1)
    assert capsys.readouterr().err.splitlines() == ["x: 0/4 runs (0 %), 00:00 elapsed"]
    progress.configure(quiet=True)
    try:
        bar = progress.counter("x", "run", 4)
        bar.update(2)
        time.sleep(0.12)
        bar.write("frictwin: r1: not run: lost")
        bar.close()
    finally:
        progress.configure(quiet=False)
    assert capsys.readouterr().err == "frictwin: r1: not run: lost\n"
    lines = progress.Lines("s", "s", 60.0, show=False, count="{n:.0f}/{total:.0f} s simulated")
    lines.update(15.0)
    assert lines.line(lines.start + 3.2) == "s: 15/60 s simulated (25 %), 00:03 elapsed, 00:09 remaining"
    assert progress.clock(3725) == "1:02:05" and progress.clock(59.9) == "00:59"


# -- shell completion -------------------------------------------------------------------------------


def _options(p: argparse.ArgumentParser, path: tuple[str, ...] = ()) -> dict[tuple[str, ...], set[str]]:
    """Every (sub)command's option strings, from the parser itself."""
    out = {path: {s for a in p._actions for s in a.option_strings}}
    for action in p._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out.update(_options(sub, (*path, name)))
    return out


@pytest.mark.parametrize("shell", ["bash", "zsh"])
def test_the_completion_script_names_every_command_and_option(shell):
    pytest.importorskip("shtab")
    proc = frictwin("completion", shell)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    words = set(re.findall(r"[\w.-]+", proc.stdout))
    options = _options(cli.parser(every=True))
    commands = {path[0] for path in options if path}
    assert commands == set(cli.COMMANDS) and commands <= words
    assert {"info", "export", "recover", "import"} <= words
    missing = {(path, o) for path, opts in options.items() for o in opts if o not in words}
    assert not missing


def _complete(script: str, *words: str, cwd: Path | None = None) -> list[str]:
    """What bash offers after ``frictwin WORDS`` (the last word being typed), through the script."""
    line = " ".join(["frictwin", *words])
    program = (
        f"{script}\n"
        f"COMP_WORDS=(frictwin {' '.join(words)}); COMP_CWORD={len(words)}; COMP_LINE={line!r}; "
        f"COMP_POINT={len(line)}\n"
        '$(complete -p frictwin | sed -E "s/.*-F ([^ ]+) .*/\\1/") frictwin "${COMP_WORDS[-1]}" '
        '"${COMP_WORDS[-2]}"\nprintf "%s\\n" "${COMPREPLY[@]}"\n'
    )
    done = subprocess.run(["bash", "-c", program], capture_output=True, text=True, timeout=30, cwd=cwd)
    assert done.returncode == 0, done.stderr
    return done.stdout.split()


@pytest.mark.skipif(not Path("/bin/bash").exists(), reason="no bash here")
def test_bash_completes_commands_and_options_with_the_script():
    pytest.importorskip("shtab")
    script = frictwin("completion", "bash").stdout
    assert _complete(script, "ru") == ["run"]
    assert set(_complete(script, "c")) == {"check", "compare", "calibrate", "completion"}
    assert _complete(script, "logs", "export", "x.mcap", "--pa") == ["--parquet"]
    assert "--encoding" in _complete(script, "run", "t2.toml", "--en")
    assert set(_complete(script, "run", "t2.toml", "--encoding", "")) == {"json", "cdr"}


@pytest.mark.skipif(not Path("/bin/bash").exists(), reason="no bash here")
def test_bash_completes_the_shipped_names_and_files(tmp_path):
    """A command's first argument: the shipped names (the data folder's files) and the files here."""
    pytest.importorskip("shtab")
    script = frictwin("completion", "bash").stdout
    (tmp_path / "t2-mine.toml").write_text("")
    stems = {kind: {p.stem for p in (DATA_DIR / kind).glob("*.toml")} for kind in ("scenarios", "studies", "sweeps")}
    assert set(_complete(script, "run", "t2-", cwd=tmp_path)) == {
        s for s in stems["scenarios"] if s.startswith("t2-")
    } | {"t2-mine.toml"}
    assert set(_complete(script, "export-ssp", "hydro-1", cwd=tmp_path)) == {
        s for s in stems["scenarios"] if s.startswith("hydro-1")
    }
    assert set(_complete(script, "study", "", cwd=tmp_path)) == stems["studies"] | {"all", "t2-mine.toml"}
    assert set(_complete(script, "sweep", "h", cwd=tmp_path)) == {s for s in stems["sweeps"] if s.startswith("h")}
    calibrations = {p.stem for p in (DATA_DIR / "calibrations").glob("stribeck-r*.toml") if "-data" not in p.stem}
    assert set(_complete(script, "calibrate", "stribeck-r", cwd=tmp_path)) == calibrations >= {"stribeck-rig"}


@pytest.mark.skipif(shutil.which("zsh") is None, reason="no zsh here")
def test_zsh_loads_the_completion_script_from_its_fpath(tmp_path):
    """The zsh script parses (zsh -n) and compinit, finding it as _frictwin on the fpath, makes it
    frictwin's completion (what zsh offers is not checked: that needs a terminal)."""
    pytest.importorskip("shtab")
    script = frictwin("completion", "zsh").stdout
    (tmp_path / "fpath").mkdir()
    (tmp_path / "fpath" / "_frictwin").write_text(script)
    assert subprocess.run(["zsh", "-n", tmp_path / "fpath" / "_frictwin"], capture_output=True).returncode == 0
    program = (
        f"fpath=({tmp_path / 'fpath'} $fpath); autoload -U compinit; compinit -u -d {tmp_path / 'dump'}; "
        "print -r -- ${_comps[frictwin]}"
    )
    done = subprocess.run(["zsh", "-f", "-c", program], capture_output=True, text=True, timeout=30)
    assert done.stdout.splitlines() == ["_frictwin"], done.stderr


def test_completion_without_shtab_is_one_line_naming_it():
    program = (
        "import sys\n"
        "class NotInstalled:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.partition('.')[0] == 'shtab':\n"
        "            raise ModuleNotFoundError(name, name=name)\n"
        "sys.meta_path.insert(0, NotInstalled())\n"
        "from orchestrator.cli import main\n"
        "sys.exit(main(['completion', 'bash']))\n"
    )
    done = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr == "frictwin: error: completion needs the package shtab: pip install shtab\n"
