"""``frictwin run --encoding cdr``: channels of Float64 scalars as ROS 2 CDR with a ``ros2msg``
schema. The bytes are checked independently (struct.unpack of each message, and mcap_ros2's
decoder when installed); the reader, ``compare`` and ``logs export`` give for a CDR log exactly
what they give for the JSON log of the same run."""

from __future__ import annotations

import json
import re
import struct
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from mcap.reader import make_reader

from orchestrator import read_log
from orchestrator.cli import main
from orchestrator.logs import layout
from orchestrator.logs.log_file import LogFile
from orchestrator.paths import SCENARIO_DIR

# a noisy one (hydro-2-ii), a quantised one (the encoder), sliding mode, and T2's five channels
SCENARIOS = {"t2-tracking-ii": 2.0, "hydro-2-ii": 2.0, "t1-square-sm": 2.0, "t2-tracking-sm-encoder": 1.5}
# ROS 2's rule for field names (rosidl): lower case, digits, single underscores, not ending in one
ROS2_FIELD = re.compile(r"^[a-z][a-z0-9]*(_[a-z0-9]+)*$")


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, dict[str, Path]]:
    out = tmp_path_factory.mktemp("cdr")
    paths = {}
    for name, stop in SCENARIOS.items():
        paths[name] = {}
        for encoding in ("json", "cdr"):
            path = out / f"{name}-{encoding}.mcap"
            assert (
                main(
                    [
                        "run",
                        str(SCENARIO_DIR / f"{name}.toml"),
                        "-o",
                        str(path),
                        "--stop-time",
                        str(stop),
                        "--encoding",
                        encoding,
                    ]
                )
                == 0
            )
            paths[name][encoding] = path
    return paths


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


@pytest.mark.parametrize("name", SCENARIOS)
def test_the_reader_gives_the_json_logs_arrays_bit_for_bit(logs, name):
    a, b = read_log(logs[name]["json"]), read_log(logs[name]["cdr"])
    assert list(a.topics) == list(b.topics)
    assert not a.problems and not b.problems
    for topic, ta in a.topics.items():
        tb = b.topics[topic]
        assert tb.encoding == "cdr" and tb.readable and ta.encoding == "json"
        assert np.array_equal(ta.times_ns, tb.times_ns)
        assert list(ta.fields) == list(tb.fields) and ta.fields
        for field, col in ta.fields.items():
            assert tb.fields[field].dtype == np.float64 and tb.fields[field].shape == col.shape
            assert np.array_equal(_bits(col), _bits(tb.fields[field])), (topic, field)
    if name == "hydro-2-ii":  # the measurement noise is there: y - x1 is not smooth
        noise = b.signal("sensor.y")[1] - b.signal("plant.x1")[1]
        assert np.std(noise) > 1e-3


def test_every_message_is_little_endian_cdr_of_the_json_messages_values(logs):
    """Independently of frictwin's reader: mcap's reader, struct.unpack of every payload."""
    import json

    path = logs["t2-tracking-ii"]
    with open(path["json"], "rb") as f:
        expected = {(c.topic, m.log_time): json.loads(m.data) for _, c, m in make_reader(f).iter_messages()}
    seen = 0
    with open(path["cdr"], "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            assert (schema.encoding, channel.message_encoding) == ("ros2msg", "cdr")
            names = [line.split()[1] for line in schema.data.decode().splitlines()]
            assert all(re.fullmatch(r"float64 \w+(  # [^#\n]+)?", line) for line in schema.data.decode().splitlines())
            data = message.data
            assert data[:4] == b"\x00\x01\x00\x00" and len(data) == 4 + 8 * len(names)
            values = struct.unpack(f"<{len(names)}d", data[4:])
            assert dict(zip(names, values, strict=True)) == expected[channel.topic, message.log_time]
            assert message.publish_time == message.log_time and values[0] == message.log_time / 1e9
            seen += 1
    assert seen == len(expected) == 5 * 2001


def test_the_schemas_follow_ros2msg_rules(logs):
    with open(logs["t2-tracking-ii"]["cdr"], "rb") as f:
        summary = make_reader(f).get_summary()
    assert len(summary.schemas) == 5
    for schema in summary.schemas.values():
        assert re.fullmatch(r"frictwin/msg/[A-Z][A-Za-z0-9]*", schema.name)
        lines = schema.data.decode().splitlines()
        assert lines[0] == "float64 t  # simulation time [s]"
        for line in lines:
            kind, name = line.partition("#")[0].split()
            assert kind == "float64" and ROS2_FIELD.match(name) and not name.endswith("_")
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr" and summary.schemas[channel.schema_id].encoding == "ros2msg"


@pytest.mark.parametrize("name", SCENARIOS)
def test_both_encodings_carry_every_unit(logs, name):
    """The JSON schema's "unit" keyword and the ros2msg comment's [unit] name the same units, the
    model's (its modelDescription, read by fmpy)."""
    from fmpy import read_model_description

    with open(logs[name]["json"], "rb") as f:
        summary = make_reader(f).get_summary()
    a, b = read_log(logs[name]["json"]), read_log(logs[name]["cdr"])
    for channel in summary.channels.values():
        schema = json.loads(summary.schemas[channel.schema_id].data)
        declared = {k: p["unit"] for k, p in schema["properties"].items() if "unit" in p and k != "t"}
        assert schema["properties"]["t"]["unit"] == "s"
        assert a.topics[channel.topic].units == declared == b.topics[channel.topic].units
        instance = channel.topic[1:]
        md = read_model_description(a.run[f"{instance}.path"])
        units = {v.name: v.unit or (v.declaredType.unit if v.declaredType else None) for v in md.modelVariables}
        assert declared == {k: units[k] for k in a.topics[channel.topic].fields if units.get(k)}


def test_mcap_ros2_decodes_the_messages(logs):
    decoder = pytest.importorskip("mcap_ros2.decoder")
    a = read_log(logs["hydro-2-ii"]["json"])
    with open(logs["hydro-2-ii"]["cdr"], "rb") as f:
        reader = make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        for _, channel, message, ros in reader.iter_decoded_messages():
            topic = a.topics[channel.topic]
            row = int(np.searchsorted(topic.times_ns, message.log_time))
            assert ros.t == message.log_time / 1e9
            assert {n: getattr(ros, n) for n in topic.fields} == {n: c[row] for n, c in topic.fields.items()}


@pytest.mark.parametrize("name", ["t2-tracking-ii", "hydro-2-ii"])
def test_compare_at_tolerance_zero_passes_and_export_gives_the_same_csv(logs, name, tmp_path, capsys):
    path = logs[name]
    assert main(["compare", str(path["json"]), str(path["cdr"]), "--rtol", "0", "--atol", "0"]) == 0
    assert "not compared" not in capsys.readouterr().out
    for encoding in ("json", "cdr"):
        assert main(["logs", "export", str(path[encoding]), "--csv", str(tmp_path / encoding)]) == 0
    files = sorted(p.name for p in (tmp_path / "json").iterdir())
    assert files and files == sorted(p.name for p in (tmp_path / "cdr").iterdir())
    for file in files:
        assert (tmp_path / "json" / file).read_bytes() == (tmp_path / "cdr" / file).read_bytes()


def _signal(name: str, vtype: str = "Float64", shape: tuple[int, ...] = ()):
    return SimpleNamespace(name=name, unit="m", description="d", type=vtype, shape=shape)


def test_channels_that_cannot_be_cdr_stay_json_in_the_same_log(tmp_path):
    """Arrays and names that are not ros2msg identifiers stay JSON; the log reads back whole."""
    channels = [
        ("a", "M", [_signal("x1"), _signal("x2_hat")], [0, 1]),
        ("b", "M", [_signal("v", shape=(2,))], [2]),
        ("c", "M", [_signal("Upper"), _signal("ok")], [4, 5]),
        ("d", "M", [_signal("trailing_")], [6]),
    ]
    times = np.arange(0, 2500, dtype=np.int64) * 1_000_000
    values = np.random.default_rng(3).standard_normal((len(times), 7)) * 10.0 ** np.arange(-6, 1)
    log = LogFile(tmp_path / "mixed.mcap", channels, {}, encoding="cdr")
    for start in range(0, len(times), 1000):
        log.write(times[start : start + 1000], values[start : start + 1000])
    log.close(layout.result_metadata("completed", "", len(times), "2.499"))
    read = read_log(tmp_path / "mixed.mcap")
    assert {t: read.topics[t].encoding for t in read.topics} == {"/a": "cdr", "/b": "json", "/c": "json", "/d": "json"}
    assert np.array_equal(read.topics["/a"]["x1"], values[:, 0]) and np.array_equal(
        read.topics["/a"]["x2_hat"], values[:, 1]
    )
    assert np.array_equal(read.topics["/b"]["v"], values[:, 2:4])
    assert np.array_equal(read.topics["/c"]["Upper"], values[:, 4])
    assert np.array_equal(read.topics["/d"]["trailing_"], values[:, 6])
    assert all(np.array_equal(t.times_ns, times) for t in read.topics.values()) and not read.problems


def test_bad_cdr_messages_are_left_out_with_a_note(tmp_path):
    """Another writer's CDR channel: big-endian or short messages are noted, not misread."""
    from mcap.writer import Writer

    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema(
            "pkg/msg/P",
            "ros2msg",
            b"# a comment\nfloat64 t\nfloat64 PI=3.14159\nfloat64 x 0.0  # metres, a default value\n",
        )
        cid = w.register_channel("/p", "cdr", sid)
        other = w.register_channel("/q", "cdr", w.register_schema("pkg/msg/Q", "ros2msg", b"int32 k\n"))
        w.add_message(other, 1, b"\x00\x01\x00\x00" + struct.pack("<i", 7), 1)
        w.add_message(cid, 1, b"\x00\x01\x00\x00" + struct.pack("<2d", 0.5, 1.5), 1)
        w.add_message(cid, 2, b"\x00\x00\x00\x00" + struct.pack(">2d", 0.5, 2.5), 2)  # big-endian
        w.add_message(cid, 3, b"\x00\x01\x00\x00" + struct.pack("<d", 0.5), 3)  # too short
        w.add_message(cid, 4, b"\x00\x01\x00\x00" + struct.pack("<2d", 0.5, 4.5), 4)
        w.finish()
    log = read_log(path)
    assert log.topics["/p"].times_ns.tolist() == [1, 4] and log.topics["/p"]["x"].tolist() == [1.5, 4.5]
    assert "left out" in log.problem
    q = log.topics["/q"]  # another layout: listed with its log times, no fields
    assert not q.readable and q.times_ns.tolist() == [1] and not q.fields


def test_the_live_view_serves_the_cdr_logs_channels_and_bytes(tmp_path):
    """--live with --encoding cdr: every channel advertised as the log has it (cdr, ros2msg,
    its schema), and /plant's messages from the first received on are the log's bytes."""
    import asyncio

    from tests.live.test_live import T2, log_messages, watch_plant

    out = tmp_path / "live.mcap"
    client, subs, (rc, _, stderr) = asyncio.run(
        watch_plant(
            str(T2), "--stop-time", "2", "--realtime", "1", "--live", "127.0.0.1:0", "--encoding", "cdr", "-o", str(out)
        )
    )
    assert rc == 0, stderr
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    channels = client.channels()
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        c = channels[channel.topic]
        assert (c["encoding"], c["schemaEncoding"], c["schemaName"], c["schema"]) == (
            "cdr",
            "ros2msg",
            schema.name,
            schema.data.decode(),
        )
    got = client.data[subs["/plant"]]
    plant = log_messages(out)["/plant"]
    times = sorted(plant)
    assert len(got) > 1000 and [t for t, _ in got] == times[times.index(got[0][0]) :]
    assert all(payload == plant[t] for t, payload in got)


def test_compare_sees_a_last_bit_difference_in_a_cdr_log(tmp_path):
    """The CDR values are really compared: one value one ulp off fails at tolerance 0."""
    channels = [("a", "M", [_signal("x1"), _signal("x2")], [0, 1])]
    times = np.arange(0, 300, dtype=np.int64) * 1_000_000
    values = np.random.default_rng(5).standard_normal((len(times), 2))
    changed = values.copy()
    changed[123, 1] = np.nextafter(changed[123, 1], np.inf)
    for name, encoding, table in (("a.mcap", "json", values), ("b.mcap", "cdr", changed), ("c.mcap", "cdr", values)):
        log = LogFile(tmp_path / name, channels, {}, encoding=encoding)
        log.write(times, table)
        log.close(layout.result_metadata("completed", "", len(times), "0.299"))
    a, b, c = (str(tmp_path / n) for n in ("a.mcap", "b.mcap", "c.mcap"))
    assert main(["compare", a, b, "--rtol", "0", "--atol", "0"]) == 1
    assert main(["compare", a, c, "--rtol", "0", "--atol", "0"]) == 0
