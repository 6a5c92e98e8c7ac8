"""Reading logs of any MCAP writer (issue 10, findings 1, 2, 11, 12, 13): every message of
finished, cut and damaged files, typed payloads, the signal syntax, CSV names, recovery.

The expected values come from the formulas the test logs were written with (tests/support/logs_make.py,
the official mcap writer) or from mcap's own reader, never from orchestrator.logs."""

from __future__ import annotations

import base64
import math

import numpy as np
import pytest
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader

from orchestrator.errors import UserError
from orchestrator.logs import payloads, signal_names
from orchestrator.logs.compare import common_signals, compare
from orchestrator.logs.csv_export import csv_name, export_csv
from orchestrator.logs.importers import Results, write_log
from orchestrator.logs.reader import read_log
from orchestrator.logs.recovery import recover
from orchestrator.logs.source import LogSource
from orchestrator.logs.summary import info
from tests.support.logs_make import MS, chunks, cut, damage, mcap_messages, official


def streamed(part, data=False) -> list:
    """The messages mcap's NonSeekingReader yields from a cut file before it fails."""
    out = []
    with open(part, "rb") as f:
        try:
            for _, c, m in NonSeekingReader(f).iter_messages(log_time_order=False):
                out.append((c.topic, m.log_time, m.data) if data else m.log_time)
        except McapError:
            pass
    return out


def test_a_finished_foreign_log_of_200000_messages_reads_every_message(tmp_path):
    path = official(tmp_path / "big.mcap", 200_000)
    log = read_log(path)
    a = log.topic("a")
    assert len(a.times_ns) == 200_000 and log.finished and not log.problems
    assert np.array_equal(a.times_ns, np.arange(200_000) * MS)
    assert np.array_equal(a["x"], np.arange(200_000) / 8) and np.array_equal(a["y"], -np.arange(200_000.0))
    assert "did not finish" not in log.status and "did not finish" not in info(path)


def test_a_small_foreign_log_and_channels_declared_inside_chunks(tmp_path):
    path = official(tmp_path / "small.mcap", 7)
    assert len(read_log(path).topic("a").times_ns) == 7
    # the official writer declares channels inside chunks: a cut file has them only there
    big = official(tmp_path / "cut.mcap", 50_000, chunk_size=64 << 10)
    index = chunks(big)
    part = cut(big, index[3].chunk_start_offset + index[3].chunk_length // 2)
    log = read_log(part)
    assert np.array_equal(log.topic("a").times_ns, np.array(streamed(part)))  # the three complete chunks
    assert not log.finished and log.status.startswith("incomplete") and "ends inside a record" in log.problem


@pytest.mark.parametrize("finished", [True, False])
def test_a_corrupt_chunk_is_reported_and_reading_goes_on(tmp_path, finished):
    path = official(tmp_path / "a.mcap", 20_000, chunk_size=32 << 10)
    bad, ci = damage(path, 2, "bad.mcap")
    if not finished:
        bad = cut(bad, chunks(path)[-1].chunk_start_offset + 100)
    log = read_log(bad)
    lost = [t for _, t, _ in mcap_messages(path) if ci.message_start_time <= t <= ci.message_end_time]
    last = chunks(path)[-1].message_start_time
    kept = [
        t
        for _, t, _ in mcap_messages(path)
        if not ci.message_start_time <= t <= ci.message_end_time and (finished or t < last)
    ]
    assert np.array_equal(log.topic("a").times_ns, np.array(kept)) and len(lost) > 100
    (problem,) = [p for p in log.problems if p.damage]
    assert f"bytes {ci.chunk_start_offset}-{ci.chunk_start_offset + ci.chunk_length}" in problem.text
    assert (problem.start_ns, problem.end_ns) == (ci.message_start_time, ci.message_end_time)
    assert log.finished is finished


def test_frictwin_float_logs_read_exactly_as_mcap_and_json_decode_them(tmp_path):
    times = np.arange(0, 3001) * MS
    rng = np.random.default_rng(3)
    values = {
        "plant.x1": rng.normal(size=3001),
        "plant.x2": rng.normal(size=3001) * 1e-300,
        "sensor.y": np.sin(times / 1e9),
    }
    path = write_log(tmp_path / "ours.mcap", Results(times, values))
    log = read_log(path)
    decoded = mcap_messages(path)
    for key, column in values.items():
        inst, var = key.split(".")
        mine = [m[var] for topic, _, m in decoded if topic == f"/{inst}"]
        assert log.topic(inst)[var].dtype == np.float64 and np.array_equal(log.topic(inst)[var], mine)
        assert np.array_equal(log.signal(key)[1], column)


TYPED = {
    "type": "object",
    "properties": {
        "t": {"type": "number"},
        "big": {"type": "integer"},
        "huge": {"type": "integer"},
        "flag": {"type": "boolean"},
        "name": {"type": "string"},
        "blob": {"type": "string", "contentEncoding": "base64"},
        "v": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3, "x-shape": [3]},
        "m": {"type": "array", "items": {"type": "integer"}, "minItems": 6, "maxItems": 6, "x-shape": [2, 3]},
    },
}


def typed(i: int, topic: str) -> dict:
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


def test_typed_payloads_become_typed_columns_exactly(tmp_path):
    path = official(tmp_path / "typed.mcap", 500, schema=TYPED, message=typed)
    a = read_log(path).topic("a")
    i = np.arange(500)
    assert a["big"].dtype == np.int64 and a["big"].tolist() == [2**63 - 1 - k for k in range(500)]
    assert a["huge"].dtype == np.uint64 and a["huge"].tolist() == [2**64 - 1 - k for k in range(500)]
    assert a["flag"].dtype == bool and np.array_equal(a["flag"], i % 3 == 0)
    assert a["name"].dtype == object and a["name"][5] == "n1"
    assert a["blob"][300] == bytes([300 % 256, 0, 255])
    assert a["v"].shape == (500, 3) and np.array_equal(a["v"][:, 1], i + 0.5)
    assert a["m"].shape == (500, 6) and a["m"].dtype == np.int64
    log = read_log(path)
    assert np.array_equal(log.signal("a.m[2,1]")[1], i * 10 + 3)  # row-major over x-shape [2, 3]
    assert np.array_equal(log.signal("a.v[3]")[1], -i) and np.array_equal(log.signal("a.m[6]")[1], i * 10 + 5)
    with pytest.raises(UserError, match="out of range"):
        log.signal("a.v[4]")
    assert "v (number[3])" in info(path) and "m (integer[2x3])" in info(path)


def test_typed_logs_compare_element_by_element_and_integers_exactly(tmp_path):
    a = official(tmp_path / "a.mcap", 200, schema=TYPED, message=typed)

    def changed(i, topic):
        m = typed(i, topic)
        if i == 150:
            m["big"] -= 1  # float64 cannot tell 2**63 - 151 from 2**63 - 152
            m["v"][1] += 1e-3
            m["name"] = "other"
        return m

    b = official(tmp_path / "b.mcap", 200, schema=TYPED, message=changed)
    assert compare(a, a).passed
    result = compare(a, b)
    failed = {d.signal: d for d in result if not d.passed}
    assert set(failed) == {"a.big", "a.v[2]", "a.name"}
    assert failed["a.big"].kind == "integer" and failed["a.big"].max_abs >= 1 and failed["a.big"].worst_time == 0.15
    assert failed["a.name"].kind == "string" and "a.m[2,3]" in {d.signal for d in result}


def test_nan_equals_nan_at_the_same_place_and_only_there(tmp_path):
    def with_nan(i, topic):
        return b'{"t": %g, "x": %s, "y": 1}' % (i / 1000, b"NaN" if i % 7 == 0 else b"%r" % (i / 3))

    a = official(tmp_path / "a.mcap", 100, message=with_nan)
    assert compare(a, a).passed and np.isnan(read_log(a).topic("a")["x"][7])
    b = official(tmp_path / "b.mcap", 100)
    (x,) = [d for d in compare(a, b) if d.signal == "a.x"]
    assert not x.passed and math.isinf(x.max_abs) and x.worst_time == 0.0


def test_coverage_and_missing_signals_fail_a_comparison(tmp_path):
    a = official(tmp_path / "a.mcap", 1000)
    half = official(tmp_path / "half.mcap", 500)
    result = compare(a, half)
    assert not result.passed and all(d.b_lacks.count == 500 for d in result)
    assert result[0].b_lacks.first_ns == 500 * MS and result[0].b_lacks.last_ns == 999 * MS
    fewer = official(tmp_path / "fewer.mcap", 1000, schema=number_schema_x(), message=lambda i, t: {"t": 0, "x": i / 8})
    only = {d.signal: d.only_in for d in compare(a, fewer)}
    assert only == {"a.x": "", "a.y": "A"} and not compare(a, fewer).passed
    assert compare(a, fewer, signals=["a.x"]).passed


def number_schema_x() -> dict:
    return {"type": "object", "properties": {"t": {"type": "number"}, "x": {"type": "number"}}}


def test_repeated_time_stamps_pair_in_order(tmp_path):
    a = official(tmp_path / "a.mcap", 300, stamp=lambda i: (i // 3) * MS)
    assert compare(a, a).passed and len(read_log(a).topic("a").times_ns) == 300
    b = official(
        tmp_path / "b.mcap",
        300,
        stamp=lambda i: (i // 3) * MS,
        message=lambda i, t: {"t": 0, "x": i / 8 + (i == 100), "y": -float(i)},
    )
    (x,) = [d for d in compare(a, b) if d.signal == "a.x"]
    assert x.samples == 300 and x.max_abs == 1.0 and x.worst_time == pytest.approx(0.033)


def test_topics_with_dots_are_addressed_by_longest_prefix_or_quoted(tmp_path):
    path = official(
        tmp_path / "dots.mcap",
        10,
        topics=("/a", "/a.b"),
        message=lambda i, t: {"t": 0, "x": i + (100 if t == "/a.b" else 0), "y": 0.0},
    )
    log = read_log(path)
    assert log.signal("a.b.x")[1][0] == 100 and log.signal('"/a".x')[1][0] == 0 and log.signal("/a.x")[1][0] == 0
    assert signal_names.split("a.b.x", ["/a", "/a.b"]) == ("/a.b", "x")
    assert signal_names.split('"/a".b.x', ["/a", "/a.b"]) == ("/a", "b.x")
    assert signal_names.name("/a", "b.x", ["/a", "/a.b"]) == '"/a".b.x'
    assert signal_names.name("/a.b", "x", ["/a", "/a.b"]) == "a.b.x"
    assert {d.signal for d in compare(path, path)} == {"a.x", "a.y", "a.b.x", "a.b.y"}


def test_nested_json_is_flattened_into_dotted_fields(tmp_path):
    path = official(
        tmp_path / "nested.mcap",
        20,
        schema_encoding="",
        message=lambda i, t: {"t": i, "pose": {"x": i, "q": {"w": -i}}, "ok": True},
    )
    log = read_log(path)
    assert np.array_equal(log.signal("a.pose.q.w")[1], -np.arange(20)) and log.topic("a")["ok"].all()
    assert compare(path, path).passed


def test_csv_names_are_one_to_one_and_the_values_round_trip(tmp_path):
    names = ["/a/b", "/a_b", "a", "/a", "/", "/x%2Fy", "/.."]
    files = {csv_name(t) for t in names}
    assert len(files) == len(names) and "a%2Fb.csv" in files and "a_b.csv" in files
    assert all("/" not in f and f not in (".csv", "..csv") for f in files)
    path = official(tmp_path / "t.mcap", 50, topics=("/a/b", "/a_b"), schema=TYPED, message=typed)
    written, problems, skipped = export_csv(path, tmp_path / "csv")
    assert [p.name for p in written] == ["a%2Fb.csv", "a_b.csv"] and not problems and not skipped
    lines = (tmp_path / "csv" / "a_b.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[:3] == ["t [s]", "big", "huge"] and "v[3]" in header and '"m[2,3]"' in lines[0]
    row = next(iter(__import__("csv").reader([lines[8]])))
    assert int(row[header.index("big")]) == 2**63 - 8 and row[header.index("flag")] == "false"
    assert float(row[header.index("v[2]")]) == 7.5 and row[0] == repr(0.007)


def test_info_reads_no_message(tmp_path, monkeypatch):
    path = official(
        tmp_path / "a.mcap",
        5000,
        chunk_size=16 << 10,
        metadata={"frictwin.run": {"scenario": "s"}},
        attachment=b"x = 1\n",
    )

    def refuse(*args):
        raise AssertionError("info decoded a message")

    monkeypatch.setattr(payloads, "parse_rows", refuse)
    text = info(path)
    assert "/a: 5000 messages, 0 .. 4.999 s, fields x, y" in text
    assert "scenario.toml (application/toml, 6 bytes)" in text


def test_logs_stream_one_chunk_at_a_time(tmp_path):
    path = official(tmp_path / "a.mcap", 20_000, chunk_size=32 << 10)
    with LogSource(path) as source:
        sizes = [len(b.messages[1][0]) for b in source.blocks()]
    assert len(sizes) == len(chunks(path)) > 10 and sum(sizes) == 20_000 and max(sizes) < 2000


@pytest.mark.parametrize("writer", ["frictwin", "official"])
def test_recover_writes_a_finished_log_any_reader_reads(tmp_path, writer):
    times = np.arange(0, 5001) * MS
    if writer == "frictwin":
        full = write_log(
            tmp_path / "run.mcap", Results(times, {"plant.x1": np.cos(times / 1e9), "sensor.y": np.sin(times / 1e9)})
        )
    else:
        full = official(
            tmp_path / "run.mcap",
            5001,
            topics=("/plant", "/sensor"),
            chunk_size=8 << 10,
            metadata={"frictwin.run": {"scenario": "x"}},
            attachment=b"stop_time = 5\n",
        )
    index = chunks(full)
    part = cut(full, index[2].chunk_start_offset + index[2].chunk_length - 3)
    before = part.read_bytes()
    out, message = recover(part, tmp_path / "rec.mcap")
    assert part.read_bytes() == before and out == tmp_path / "rec.mcap"
    with open(out, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        kept = [(c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages()]
        attachments = list(reader.iter_attachments())
    expected = streamed(part, data=True)  # what mcap's streaming reader gets from the .part
    end = max(s for _, s, _ in expected)
    assert sorted(kept) == sorted(expected) and len(kept) == summary.statistics.message_count > 200
    assert meta["frictwin.result"]["status"] == "recovered" and f"{end / 1e9:.9g} s" in message
    assert meta["frictwin.result"]["end_time"] == repr(end / 1e9)
    if writer == "official":
        assert meta["frictwin.run"] == {"scenario": "x"} and attachments[0].data == b"stop_time = 5\n"


def test_import_keeps_array_elements_apart_and_they_compare_with_a_typed_log(tmp_path):
    from orchestrator.cli import main

    csv = tmp_path / "r.csv"
    csv.write_text("time,a.v[1],a.v[2],a.v[3]\n0,0,0.5,0\n\n0.001,1,1.5,-1\n")
    assert main(["logs", "import", str(csv), "--format", "columns", "-o", str(tmp_path / "csv.mcap")]) == 0
    v = np.arange(2.0)[:, None] * [1, 1, -1] + [0, 0.5, 0]
    np.savez(tmp_path / "r.npz", time=np.array([0, 0.001]), **{"a.v": v})
    npz = ["logs", "import", str(tmp_path / "r.npz"), "--format", "columns", "-o", str(tmp_path / "npz.mcap")]
    assert main(npz) == 0
    typed_log = official(tmp_path / "typed.mcap", 2, schema=TYPED, message=typed)
    for imported in ("csv.mcap", "npz.mcap"):
        log = read_log(tmp_path / imported)
        assert list(log.topic("a").fields) == ["v[1]", "v[2]", "v[3]"]
        result = compare(tmp_path / imported, typed_log, signals=["a.v[1]", "a.v[2]", "a.v[3]"])
        assert result.passed and [d.samples for d in result] == [2, 2, 2]


def test_logs_built_in_code_compare_too(tmp_path):
    from orchestrator.logs.reader import Log, Topic

    def log(values):
        topic = Topic("/p", np.arange(4) * MS, {"x": np.asarray(values, dtype=float), "n": np.arange(4)})
        return Log(tmp_path, {"/p": topic}, {}, [], True)

    assert compare(log([0, 1, 2, 3]), log([0, 1, 2, 3])).passed
    assert [d.signal for d in compare(log([0, 1, 2, 3]), log([0, 1, 2, 4])) if not d.passed] == ["p.x"]
    assert common_signals(log([0, 1, 2, 3]), log([1, 1, 1, 1])) == ["p.x", "p.n"]


def test_float_channels_read_as_python_json_reads_them(tmp_path):
    """A channel of numbers is parsed by orjson (what json refuses or reads otherwise falls back
    to it): every bit pattern's double, integers beyond 64 bits and 1e400 in a number field read
    as float(json.loads(...)) gives them."""
    import json

    rng = np.random.default_rng(5)
    doubles = rng.integers(0, 2**64 - 1, 3000, dtype=np.uint64, endpoint=True).view(np.float64)
    texts = [repr(float(x)).encode() for x in doubles[np.isfinite(doubles)]]
    texts += [
        b"-0.0",
        b"5e-324",
        b"1.7976931348623157e308",
        str(2**70 + 1).encode(),
        b"-" + str(3**45).encode(),
        b"12345678901234567890123",
        b"1E5",
        b"0.1e-400",
        b"1e400",
    ]

    def message(i, topic):
        return b'{"t": %r, "x": %s, "y": %d}' % (i / 1000, texts[i], i)

    for name, order in (("plain", texts[:-1]), ("with-1e400", texts)):
        texts = order
        log = read_log(official(tmp_path / f"{name}.mcap", len(order), message=message))
        x = log.topic("a")["x"]
        want = np.array([float(json.loads(t)) for t in order])
        assert x.dtype == np.float64 and np.array_equal(x.view(np.uint64), want.view(np.uint64))
        assert log.topic("a")["y"].tolist() == list(range(len(order)))


def test_csv_cells_of_floats_are_repr_of_the_values(tmp_path):
    """Every double's text in an exported CSV is Python's repr of it: every bit pattern, the
    notation edges, tiny values, -0.0, NaN and infinities (which JSON has no text for)."""
    import json

    rng = np.random.default_rng(8)
    doubles = rng.integers(0, 2**64 - 1, 2000, dtype=np.uint64, endpoint=True).view(np.float64)
    texts = [repr(float(x)).encode() for x in doubles[np.isfinite(doubles)]]
    texts += [b"-0.0", b"5e-324", b"3e-05", b"1e-07", b"1e16", b"NaN", b"Infinity", b"-Infinity", b"1e400"]

    def message(i, topic):
        return b'{"t": %r, "x": %s, "y": %s}' % (i / 1000, texts[i], texts[-1 - i])

    log = official(tmp_path / "a.mcap", len(texts), message=message)
    export_csv(log, tmp_path / "csv")
    lines = (tmp_path / "csv" / "a.csv").read_text().splitlines()
    assert lines[0] == "t [s],x,y" and len(lines) == len(texts) + 1
    want = [
        [repr(i / 1000), repr(float(json.loads(texts[i]))), repr(float(json.loads(texts[-1 - i])))]
        for i in range(len(texts))
    ]
    assert [line.split(",") for line in lines[1:]] == want
