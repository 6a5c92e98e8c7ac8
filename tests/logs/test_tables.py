"""A log's topics as tables (Arrow, pandas, Parquet), the units every schema and CSV header
carries, and a run's log in memory from ``run_scenario(s, None)``.

Independent expectations: messages written by mcap's own writer (``official``) or read back with
mcap's reader and ``json`` alone, the units of the FMUs' modelDescription read by fmpy, pandas'
own CSV reader, and JSON Schema validation by the ``jsonschema`` package.
"""

from __future__ import annotations

import base64
import json
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader

from orchestrator import read_log, run_scenario
from orchestrator.cli import main
from orchestrator.paths import ROOT, SCENARIO_DIR
from tests.support.logs_make import MS, official

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

T2 = SCENARIO_DIR / "t2-tracking-ii.toml"
T1 = SCENARIO_DIR / "t1-sine-ii.toml"
TYPED = {
    "type": "object",
    "properties": {
        "t": {"type": "number"},
        "big": {"type": "integer", "description": "a counter [1]"},
        "huge": {"type": "integer"},
        "flag": {"type": "boolean"},
        "name": {"type": "string"},
        "blob": {"type": "string", "contentEncoding": "base64"},
        "v": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3, "x-shape": [3]},
        "m": {"type": "array", "items": {"type": "integer"}, "minItems": 6, "maxItems": 6, "x-shape": [2, 3]},
    },
}


def typed(i: int, topic: str = "/a") -> dict:
    return {
        "t": i / 1000,
        "big": 2**63 - 1 - i,
        "huge": 2**64 - 1 - i,
        "flag": i % 3 == 0,
        "name": f"n{i % 4}",
        "blob": base64.b64encode(bytes([i % 256, 0, 255])).decode(),
        "v": [i, i + 0.5, -i],
        "m": [i * 10 + k for k in range(6)],
    }


def _mcap(path) -> dict[str, list[tuple[int, dict]]]:
    """Topic -> [(log time, message)], by mcap's reader and json alone."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
    return out


def _model_units(log) -> dict[str, dict[str, str]]:
    """Instance -> variable -> unit, from each FMU's modelDescription (fmpy)."""
    from fmpy import read_model_description

    out = {}
    for inst in log.run["instances"].split(","):
        md = read_model_description(log.run[f"{inst}.path"])
        out[inst] = {
            v.name: v.unit or (v.declaredType.unit if v.declaredType else None) or "" for v in md.modelVariables
        }
    return out


@pytest.fixture(scope="module")
def t2(tmp_path_factory):
    path = tmp_path_factory.mktemp("t2") / "t2.mcap"
    assert main(["run", str(T2), "-o", str(path), "--stop-time", "2", "-q"]) == 0
    return path


def test_every_field_of_every_schema_has_its_models_unit_and_foxglove_reads_the_schema(t2):
    """``"unit"`` beside type and description; the schema still a JSON Schema every message of its
    channel validates against (what Foxglove and any validator read: an unknown keyword is an
    annotation), the description still ending in the unit."""
    jsonschema = pytest.importorskip("jsonschema")
    log = read_log(t2)
    units = _model_units(log)
    messages = _mcap(t2)
    with open(t2, "rb") as f:
        summary = make_reader(f).get_summary()
    for channel in summary.channels.values():
        schema = json.loads(summary.schemas[channel.schema_id].data)
        jsonschema.Draft202012Validator.check_schema(schema)
        validator = jsonschema.Draft202012Validator(schema)
        for _, message in messages[channel.topic][::100]:
            validator.validate(message)
        props = schema["properties"]
        assert props["t"] == {"type": "number", "unit": "s", "description": "simulation time [s]"}
        inst = channel.topic[1:]
        for name, prop in props.items():
            if name != "t":
                unit = units[inst][name]
                assert prop.get("unit", "") == unit, (channel.topic, name)
                assert prop["description"].endswith(f" [{unit}]") if unit else "[" not in prop["description"]
        assert log.topics[channel.topic].units == {n: u for n, u in units[inst].items() if u and n in props}


def test_the_csv_header_gives_each_unit_and_pandas_reads_numbers(t2, tmp_path):
    pd = pytest.importorskip("pandas")
    assert main(["logs", "export", str(t2), "--csv", str(tmp_path)]) == 0
    units = _model_units(read_log(t2))
    frame = pd.read_csv(tmp_path / "plant.csv")
    want = ["t [s]"] + [f"{v} [{units['plant'][v]}]" for v in ("x1", "x2", "u_applied")]
    assert list(frame.columns) == want and all(frame.dtypes == np.float64)
    times, x1 = zip(*((t, m["x1"]) for t, m in _mcap(t2)["/plant"]), strict=True)
    assert frame["t [s]"].tolist() == [t / 1e9 for t in times] and frame["x1 [rad]"].tolist() == list(x1)


def test_an_exported_csv_is_an_input_table_by_its_plain_names(tmp_path):
    """The unit in a header is not part of the column's name: the plant replaced by its own
    exported CSV (`x1 [rad]`, ...) has the output x1, and the observer it feeds sees what it saw."""
    first = run_scenario(T1, tmp_path / "t1.mcap", stop_time=1.0)
    assert first.completed
    assert main(["logs", "export", str(tmp_path / "t1.mcap"), "--csv", str(tmp_path / "csv")]) == 0
    header = (tmp_path / "csv" / "plant.csv").read_text().splitlines()[0]
    assert header == "t [s],x1 [rad],x2 [rad/s],u_applied [N.m]"
    text = T1.read_text().replace('    "source.u -> plant.u",\n', "")
    start = text.index("[instances.plant]")
    end = text.index("[instances.", start + 1)
    table = f'[instances.plant]\ntable = "{tmp_path / "csv" / "plant.csv"}"\ninterpolation = "hold"\n\n'
    scenario = tmp_path / "t1-table.toml"
    scenario.write_text(text[:start] + table + text[end:])
    replay = run_scenario(scenario, None, stop_time=1.0)
    assert replay.completed, replay.message
    assert replay.log.topic("/plant").units == {}  # a table's columns carry no unit
    for signal in ("sensor.y", "observer.x2_hat", "observer.theta1_hat"):
        assert np.array_equal(replay.log.signal(signal)[1], first.log.signal(signal)[1]), signal


def test_a_topic_as_arrow_keeps_every_type_exactly(tmp_path):
    path = official(tmp_path / "typed.mcap", 300, schema=TYPED, message=typed)
    table = read_log(path).topic("/a").to_arrow()
    types = {f.name: str(f.type) for f in table.schema}
    assert types == {
        "t_ns": "int64",
        "big": "int64",
        "huge": "uint64",
        "flag": "bool",
        "name": "string",
        "blob": "binary",
        "v": "fixed_size_list<item: double>[3]",
        "m": "fixed_size_list<item: int64>[6]",
    }
    assert table.schema.field("m").metadata[b"x-shape"] == b"[2, 3]"
    assert table.schema.field("big").metadata == {b"unit": b"1", b"description": b"a counter [1]"}
    assert table.schema.field("t_ns").metadata[b"unit"] == b"ns" and table.schema.metadata[b"topic"] == b"/a"
    rows = table.to_pylist()
    assert [r["t_ns"] for r in rows] == [i * MS for i in range(300)]
    for i in (0, 1, 150, 299):
        want = typed(i)
        got = rows[i]
        assert got["blob"] == base64.b64decode(want.pop("blob")) and want.pop("t") == i / 1000
        assert {k: got[k] for k in want} == want


def test_a_topic_as_pandas_has_seconds_for_index_and_array_elements_as_columns(tmp_path):
    pd = pytest.importorskip("pandas")
    path = official(tmp_path / "typed.mcap", 50, schema=TYPED, message=typed)
    frame = read_log(path).topic("a").to_pandas()
    assert isinstance(frame, pd.DataFrame) and frame.index.name == "t"
    assert frame.index.tolist() == [i / 1000 for i in range(50)]
    assert list(frame.columns[:6]) == ["t_ns", "big", "huge", "flag", "name", "blob"]
    assert [c for c in frame.columns if c.startswith("m[")] == [f"m[{r},{c}]" for r in (1, 2) for c in (1, 2, 3)]
    assert frame["m[2,1]"].tolist() == [i * 10 + 3 for i in range(50)] and frame["v[2]"].iloc[7] == 7.5
    assert frame["huge"].iloc[3] == 2**64 - 4 and frame["flag"].dtype == bool
    assert frame.attrs["units"] == {"t_ns": "ns", "big": "1"} and frame.attrs["topic"] == "/a"


def test_parquet_export_streams_one_file_per_topic_with_units(t2, tmp_path):
    """Every topic's file: t_ns = the log times, the fields = the JSON messages' values, the units
    the models'; a second topic layout (more rows than a row group) in several row groups."""
    assert main(["logs", "export", str(t2), "--parquet", str(tmp_path / "pq")]) == 0
    messages = _mcap(t2)
    units = _model_units(read_log(t2))
    assert sorted(p.name for p in (tmp_path / "pq").iterdir()) == sorted(f"{t[1:]}.parquet" for t in messages)
    for topic, rows in messages.items():
        table = pq.read_table(tmp_path / "pq" / f"{topic[1:]}.parquet")
        assert table.column("t_ns").to_pylist() == [t for t, _ in rows]
        for name in rows[0][1]:
            if name != "t":
                assert table.column(name).to_pylist() == [m[name] for _, m in rows], (topic, name)
                unit = table.schema.field(name).metadata.get(b"unit", b"").decode()
                assert unit == units[topic[1:]][name]
    many = official(tmp_path / "many.mcap", 70_000, chunk_size=64 << 10)
    assert main(["logs", "export", str(many), "--parquet", str(tmp_path / "many")]) == 0
    file = pq.ParquetFile(tmp_path / "many" / "a.parquet")
    assert file.metadata.num_rows == 70_000 and file.metadata.num_row_groups == 2
    column = file.read().column("x").to_numpy()
    assert np.array_equal(column, np.arange(70_000) / 8)
    assert not list((tmp_path / "many").glob("*.part"))


BLOCK = """
import sys

class NotInstalled:  # finds no {module}, as when it is not installed
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] == {module!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)

sys.meta_path.insert(0, NotInstalled())
from orchestrator import read_log
from orchestrator.cli import main
try:
    read_log(sys.argv[1]).topic("/plant").{method}()
except ImportError as exc:
    print("ImportError:", exc)
sys.exit(main(["logs", "export", sys.argv[1], "--parquet", sys.argv[2]]))
"""


@pytest.mark.parametrize("module, method", [("pyarrow", "to_arrow"), ("pandas", "to_pandas")])
def test_a_missing_table_library_is_one_clear_error_naming_the_extra(t2, tmp_path, module, method):
    done = subprocess.run(
        [sys.executable, "-c", BLOCK.format(module=module, method=method), str(t2), str(tmp_path / "pq")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    install = {"pyarrow": "pip install frictwin[sweep]", "pandas": "pip install pandas"}[module]
    assert done.stdout.splitlines()[0] == (
        f"ImportError: frictwin's tables need {module}, which is not installed: {install}"
    )
    if module == "pyarrow":  # the command line: one line, exit 2
        assert done.returncode == 2 and done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
        assert "--parquet: frictwin's tables need pyarrow" in done.stderr and "frictwin[sweep]" in done.stderr
    else:
        assert done.returncode == 0, done.stderr


def test_run_scenario_without_a_file_gives_the_log_read_log_would(tmp_path):
    """``result.log`` in memory: the topics, fields, units and values of the recorded file."""
    memory = run_scenario(T2, None, stop_time=1.5)
    recorded = run_scenario(T2, tmp_path / "t2.mcap", stop_time=1.5)
    assert memory.completed and memory.log.status == "completed" and recorded.path == tmp_path / "t2.mcap"
    a, b = memory.log, read_log(tmp_path / "t2.mcap")
    assert list(a.topics) == list(b.topics)
    for name, topic in b.topics.items():
        assert np.array_equal(a.topics[name].times_ns, topic.times_ns) and a.topics[name].units == topic.units
        for field, column in topic.fields.items():
            assert np.array_equal(a.topics[name][field], column), (name, field)
    t, x1 = memory.log.signal("plant.x1")
    assert np.array_equal(x1, recorded.log.signal("plant.x1")[1]) and t[-1] == 1_500_000_000
    pd = pytest.importorskip("pandas")
    frame = memory.log.topic("/plant").to_pandas()
    assert isinstance(frame, pd.DataFrame) and frame["x1"].tolist() == x1.tolist()


def test_a_cdr_log_gives_the_json_logs_tables_metadata_too(t2, tmp_path):
    """The same run in CDR: its Parquet files equal the JSON log's, the units and descriptions of
    the ros2msg comments as field metadata (schemas compared with their metadata)."""
    cdr = tmp_path / "t2-cdr.mcap"
    assert main(["run", str(T2), "-o", str(cdr), "--stop-time", "2", "--encoding", "cdr", "-q"]) == 0
    for log, out in ((t2, "json"), (cdr, "cdr")):
        assert main(["logs", "export", str(log), "--parquet", str(tmp_path / out)]) == 0
    names = sorted(p.name for p in (tmp_path / "json").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "cdr").iterdir()) and len(names) == 5
    for name in names:
        a, b = pq.read_table(tmp_path / "json" / name), pq.read_table(tmp_path / "cdr" / name)
        assert a.schema.equals(b.schema, check_metadata=True) and a.equals(b), name
    plant = read_log(cdr).topic("/plant")
    assert plant.descriptions["x2"] == "Angular speed [rad/s]" and plant.units["x2"] == "rad/s"


def test_parquet_into_a_file_is_refused_before_anything_is_written(t2, tmp_path, capsys):
    """Both folders are checked first: a --parquet that is a file leaves no CSV folder behind."""
    (tmp_path / "file").write_text("")
    code = main(["logs", "export", str(t2), "--csv", str(tmp_path / "csv"), "--parquet", str(tmp_path / "file")])
    assert code == 2 and not (tmp_path / "csv").exists()
    assert (
        capsys.readouterr().err == f"frictwin: error: --parquet {tmp_path / 'file'}: is a regular file, not a folder\n"
    )
    assert main(["logs", "export", str(t2), "--parquet", ""]) == 2
    assert capsys.readouterr().err.startswith('frictwin: error: --parquet "": an empty name')
