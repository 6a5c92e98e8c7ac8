"""The bulk message encoder (orchestrator.logs.messages): the same bytes as json.dumps of each
message's dict (floats as Python's repr writes them), every double read back exactly, and
chunks that mcap's own reader reads with their CRCs checked. A log's chunks are laid out by the
native record layout (``native/records.c``) and, where it is not built, by a %-format:
the chunk tests run on both."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from mcap.reader import make_reader

from orchestrator.logs import layout, messages
from orchestrator.logs.log_file import LogFile
from orchestrator.logs.messages import ChunkEncoder, channel_format, float_tokens, format_payloads


def _doubles(n: int, seed: int = 7) -> np.ndarray:
    """Doubles of every exponent (random bit patterns), typical magnitudes, and the edges where
    repr changes notation (1e-4, 1e-5, 1e16) or precision (subnormals, the largest double)."""
    rng = np.random.default_rng(seed)
    bits = rng.integers(0, 2**64 - 1, n, dtype=np.uint64, endpoint=True)
    anywhere = bits.view(np.float64)
    typical = rng.standard_normal(n) * 10.0 ** rng.integers(-12, 18, n)
    edges = [
        0.0,
        -0.0,
        1e-4,
        -1e-4,
        1e-5,
        1e-9,
        1e-10,
        1e16,
        -1e16,
        1e15,
        5e-324,
        -5e-324,
        2.2250738585072014e-308,
        1.7976931348623157e308,
        0.1,
        1 / 3,
        2.0**53,
        2.0**53 + 2,
        123456789.125,
    ]
    near = [np.nextafter(x, d) for x in (1e-4, 1e-5, 1e-9, 1e16, 1e-10) for d in (0.0, np.inf)]
    values = np.concatenate([anywhere, typical, edges, near, 10.0 ** np.arange(-30, 31)])
    return values[np.isfinite(values)]


def test_every_double_is_written_as_repr_writes_it():
    values = _doubles(300_000)
    values = values[: len(values) // 3 * 3]
    tokens, lengths = float_tokens(values.reshape(-1, 3))
    expected = [repr(x).encode() for x in values.tolist()]
    assert tokens == expected
    assert lengths.shape == (len(values) // 3, 3)
    assert lengths.ravel().tolist() == [len(e) for e in expected]
    assert [float(t) for t in tokens] == values.tolist()  # and they read back exactly


def _signal(name: str, vtype: str = "Float64", shape: tuple[int, ...] = ()):
    return SimpleNamespace(name=name, unit="", description="", type=vtype, shape=shape)


NAMES = ["x1", 'q "quoted"', "100% sure", "back\\slash", "ünï", "a,b", "}{"]


def _expected(signals, first: list[int], times_ns: np.ndarray, values: np.ndarray) -> list[bytes]:
    """The messages as json.dumps makes them from dicts (an independent writer of the layout)."""
    out = []
    for row, t_ns in enumerate(times_ns.tolist()):
        message = {"t": t_ns / 1e9}
        for sig, col in zip(signals, first, strict=True):
            n = int(np.prod(sig.shape)) if sig.shape else 0
            message[sig.name] = values[row, col : col + n].tolist() if n else float(values[row, col])
        out.append(json.dumps(message, separators=(",", ":")).encode())
    return out


def _rows(n: int, width: int, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    values = _doubles(n * width, seed)[: n * width].reshape(n, width)
    times = 1_000_000 * np.arange(n, dtype=np.int64) + 123
    return times, values


def test_float_channels_match_json_dumps_of_the_same_dicts():
    signals = [_signal(n) for n in NAMES] + [_signal("v", shape=(2, 3)), _signal("f32", "Float32")]
    first = [0, 1, 2, 3, 4, 5, 6, 7, 13]
    times, values = _rows(257, 14)
    fmt = channel_format(signals, first)
    assert fmt.floats
    assert format_payloads([fmt], times, values) == [_expected(signals, first, times, values)]


def test_typed_channels_keep_their_json_and_mix_with_float_ones():
    floats = [_signal("a"), _signal("100%")]
    ints = [_signal("k", "Int32"), _signal("b", "Boolean")]
    times, values = _rows(50, 4)
    values[:, 2] = np.arange(50) - 25
    values[:, 3] = np.arange(50) % 2
    f, i = channel_format(floats, [0, 1]), channel_format(ints, [2, 3])
    assert not i.floats
    typed = [
        json.dumps({"t": t / 1e9, "k": int(k), "b": bool(b)}, separators=(",", ":")).encode()
        for t, k, b in zip(times.tolist(), values[:, 2].tolist(), values[:, 3].tolist(), strict=True)
    ]
    assert format_payloads([f, i], times, values) == [_expected(floats, [0, 1], times, values), typed]
    assert not ChunkEncoder([f, i], [1, 2]).bulk  # such a log is written message by message


@pytest.fixture(params=["native", "python"])
def record_layout(request, monkeypatch):
    """Chunks laid out by records.c, then by the %-format that stands in when it is not built."""
    if request.param == "native":
        assert messages._records() is not None, "the record layout is not built (frictwin build)"
    else:
        monkeypatch.setattr(messages, "_records", lambda: None)
    return request.param


def _channels():
    return [
        ("plant", "Plant", [_signal(n) for n in NAMES[:4]], [0, 1, 2, 3]),
        ("arr", "Arr", [_signal("m", shape=(3,)), _signal("}{")], [4, 7]),
        ("one", "One", [_signal("u")], [8]),
    ]


@pytest.mark.parametrize("rows", [1, 2, 999])
def test_a_bulk_chunk_reads_back_with_mcap_crcs_checked(tmp_path, rows, record_layout):
    channels = _channels()
    log = LogFile(tmp_path / "x.mcap", channels, {layout.RUN_METADATA: {"scenario": "x"}})
    assert log.encoder.bulk
    batches = [_rows(rows, 9, seed) for seed in (1, 2)]
    batches[1] = (batches[1][0] + 10**12, batches[1][1])
    for times, values in batches:
        log.write(times, values)
    log.close(layout.result_metadata("completed", "", 2 * rows, "0"))
    with open(tmp_path / "x.mcap", "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        got = [(c.topic, m.log_time, m.publish_time, m.data) for _, c, m in reader.iter_messages(log_time_order=False)]
        stats = reader.get_summary().statistics
    want = []
    for times, values in batches:
        per = [_expected(sigs, first, times, values) for _, _, sigs, first in channels]
        for r, t in enumerate(times.tolist()):
            want += [(f"/{inst}", t, t, per[c][r]) for c, (inst, *_) in enumerate(channels)]
    assert got == want
    assert stats.message_count == len(want) and stats.chunk_count == 2
    assert dict(stats.channel_message_counts) == {1: 2 * rows, 2: 2 * rows, 3: 2 * rows}


def test_channel_ids_holding_a_percent_byte_keep_their_heads(record_layout):
    """Record heads are part of the batch's %-format: channel 37 is b'%\\x00', 0x2525 is b'%%'."""
    import struct

    ids = [37, 0x2525, 1]
    channels = _channels()
    times, values = _rows(20, 9)
    raw, starts = ChunkEncoder([channel_format(s, c) for _, _, s, c in channels], ids).encode(times, values)
    records, at = [], 0
    while at < len(raw):
        opcode, length, channel, sequence, log_time, publish_time = struct.unpack_from("<BQHIQQ", raw, at)
        records.append((at, opcode, channel, sequence, log_time, publish_time, bytes(raw[at + 31 : at + 9 + length])))
        at += 9 + length
    per = [_expected(sigs, first, times, values) for _, _, sigs, first in channels]
    assert records == [
        (int(starts[r, c]), 5, ids[c], 0, t, t, per[c][r]) for r, t in enumerate(times.tolist()) for c in range(3)
    ]


def test_a_batch_is_any_float64_array_of_rows(tmp_path, record_layout):
    """A batch buffer's rows as a C kernel or the Python loop hands them: contiguous, a slice of
    a larger buffer, column-major: the same log."""
    times, values = _rows(300, 9)
    bigger = np.zeros((400, 12))
    bigger[:300, 2:11] = values
    data = {}
    for name, block in (("c", values), ("view", bigger[:300, 2:11]), ("fortran", np.asfortranarray(values))):
        log = LogFile(tmp_path / f"{name}.mcap", _channels(), {layout.RUN_METADATA: {"scenario": "x"}})
        log.write(times, block)
        log.close(layout.result_metadata("completed", "", 300, "0"))
        with open(tmp_path / f"{name}.mcap", "rb") as f:
            data[name] = [(m.log_time, m.data) for _, _, m in make_reader(f).iter_messages()]
    assert len(data["c"]) == 900 and data["view"] == data["c"] and data["fortran"] == data["c"]


def test_every_double_of_a_chunk_is_written_as_repr_writes_it(record_layout):
    """Every exponent, the notation and precision edges, tiny values (orjson's text replaced by
    repr's) in runs and alone, in a chunk of three channels."""
    values = _doubles(60_000, seed=11)
    values = np.concatenate([values, np.full(50, 3e-5), np.full(50, -1e-7)])
    values = values[: len(values) // 9 * 9].reshape(-1, 9)
    times = 1_000_000 * np.arange(len(values), dtype=np.int64)
    channels = _channels()
    raw, starts = ChunkEncoder([channel_format(s, c) for _, _, s, c in channels], [1, 2, 3]).encode(times, values)
    per = [_expected(sigs, first, times, values) for _, _, sigs, first in channels]
    ends = np.append(starts.ravel()[1:], len(raw))
    got = [bytes(raw[a + 31 : b]) for a, b in zip(starts.ravel().tolist(), ends.tolist(), strict=True)]
    assert got == [per[c][r] for r in range(len(values)) for c in range(3)]
