"""Cost of recording per message: our log writer against encoding the same messages otherwise.

The batches are those of 60 s of t2-tracking-ii at 1 ms (run once, unrecorded, in this process):
61 batches, 300,005 messages on 5 channels. Timed in this process, interleaved, fastest of
``--repeat``:

* ``ours``: ``LogFile.write`` of every batch and ``close``: encoding, MCAP records, chunk and
  message indexes, zstd, the file (what a run's recording costs);
* ``ours, cdr``: the same with ``encoding="cdr"`` (``frictwin run --encoding cdr``: every channel
  ROS 2 CDR, each batch's chunk one numpy structured array);
* ``per-value repr``: the encoding this replaced (each float through ``%r``, one message per
  channel and row) into the same writer;
* ``json.dumps``: one call per message of the dict it holds (dicts built beforehand, untimed),
  nothing written; ``orjson.dumps``: one call per batch of its messages' dicts, as one JSON list
  (orjson's fastest form: one call per message costs about 2 us each once the results are kept);
* ``compress``: our zstd compressor and the CRC of the same chunks' bytes, nothing else: the floor
  of any writer of these chunks;
* ``cdr records``: the same CDR records packed by numpy and compressed, nothing else (the
  evaluation before ``--encoding cdr`` was added: the floor of the CDR writer).

    .venv/bin/python -m benchmarks.recording_speed [--repeat 5]
"""

from __future__ import annotations

import argparse
import gc
import json
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np
import orjson
import zstandard

from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import Observer, run
from orchestrator.logs import layout, mcap_writer
from orchestrator.logs.log_file import LogFile
from orchestrator.logs.mcap_writer import _HEADER, BatchWriter
from orchestrator.paths import SCENARIO_DIR

SCENARIO = SCENARIO_DIR / "t2-tracking-ii.toml"


class Capture(Observer):
    """An observer keeping copies of the batches and the recorded columns."""

    def begin(self, info) -> None:
        signals = info.system.signals()
        self.channels = [
            (inst, info.system.slaves[inst].model, signals[inst], [slot for _, slot in cols])
            for inst, cols in info.columns.items()
        ]
        self.batches = []

    def samples(self, times_ns: np.ndarray, values: np.ndarray) -> None:
        self.batches.append((times_ns.copy(), values.copy()))

    def end(self, result) -> None:
        pass


def ours(path: Path, capture: Capture, encoding: str = "json") -> None:
    log = LogFile(path, capture.channels, {layout.RUN_METADATA: {"scenario": "bench"}}, encoding=encoding)
    for times, values in capture.batches:
        log.write(times, values)
    log.close(layout.result_metadata("completed", "", 0, "60.0"))


def per_value_repr(path: Path, capture: Capture) -> None:
    """The previous encoder: a str %-format per channel with %r per float, then the writer."""
    templates = [(layout.message_template(sigs), cols) for _, _, sigs, cols in capture.channels]
    with open(path, "wb") as f:
        writer = BatchWriter(f)
        writer.start(library="bench")
        ids = [writer.register_channel(layout.topic(inst), "json", 0) for inst, *_ in capture.channels]
        for times, values in capture.batches:
            seconds = list(map(repr, (times / 1e9).tolist()))
            payloads = []
            for template, cols in templates:
                table = np.empty((len(times), 1 + len(cols)), dtype=object)
                table[:, 1:] = values[:, cols]
                table[:, 0] = seconds
                payloads.append(((template * len(times)) % tuple(table.ravel())).encode().split(b"\n")[:-1])
            writer.add_batch(times, ids, payloads)
        writer.finish()


def cdr(capture: Capture) -> list[tuple[bytes, int]]:
    """The floor of the CDR writer: the same messages as ROS 2 CDR (little-endian
    encapsulation, then t and every value as float64), every chunk's records packed by one
    numpy structured array per batch (fixed-size messages need no formatting), compressed."""
    compressor = mcap_writer.compressor()
    fields = []
    for c, (_, _, _, cols) in enumerate(capture.channels):
        fields += [(f"h{c}", "V31"), (f"e{c}", "<u4"), (f"t{c}", "<f8"), (f"v{c}", "<f8", (len(cols),))]
    row = np.dtype(fields)
    heads = []
    for c, (_, _, _, cols) in enumerate(capture.channels):
        head = np.zeros(1, dtype=_HEADER)
        head["opcode"], head["length"], head["channel"] = 5, 22 + 4 + 8 * (1 + len(cols)), c + 1
        heads.append(head)
    out = []
    for times, values in capture.batches:
        table = np.zeros(len(times), dtype=row)
        for c, (_, _, _, cols) in enumerate(capture.channels):
            head = np.repeat(heads[c], len(times))
            head["log_time"] = head["publish_time"] = times
            table[f"h{c}"] = head.view("V31")
            table[f"e{c}"] = 0x00000100  # CDR_LE encapsulation: 00 01 00 00
            table[f"t{c}"] = times / 1e9
            table[f"v{c}"] = values[:, cols]
        raw = table.tobytes()
        out.append((compressor.compress(raw), zlib.crc32(raw)))
    return out


def same_arrays(a: Path, b: Path) -> bool:
    """Whether two logs read back as the same times and columns, bit for bit."""
    from orchestrator.logs.reader import read_log

    ta, tb = read_log(a).topics, read_log(b).topics
    return list(ta) == list(tb) and all(
        np.array_equal(ta[t].times_ns, tb[t].times_ns)
        and list(ta[t].fields) == list(tb[t].fields)
        and all(np.array_equal(c.view(np.uint64), tb[t].fields[n].view(np.uint64)) for n, c in ta[t].fields.items())
        for t in ta
    )


def dicts(capture: Capture) -> list[dict]:
    out = []
    for times, values in capture.batches:
        for row, t in enumerate((times / 1e9).tolist()):
            for _, _, sigs, cols in capture.channels:
                out.append({"t": t, **{s.name: float(values[row, c]) for s, c in zip(sigs, cols, strict=True)}})
    return out


def chunks(path: Path) -> list[bytes]:
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f:
        return [
            zstandard.ZstdDecompressor().decompress(r.data, max_output_size=r.uncompressed_size)
            for r in StreamReader(f, skip_magic=False, emit_chunks=True).records
            if isinstance(r, Chunk)
        ]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args()
    capture = Capture()
    assert run(sc.load(SCENARIO), [capture]).completed
    messages = sum(len(t) for t, _ in capture.batches) * len(capture.channels)
    rows = dicts(capture)
    per_batch = len(capture.batches[0][0]) * len(capture.channels)
    compressor = mcap_writer.compressor()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        ours(out / "warm.mcap", capture)
        ours(out / "warm-cdr.mcap", capture, "cdr")
        same = same_arrays(out / "warm.mcap", out / "warm-cdr.mcap")
        sizes = [(out / f).stat().st_size / 1e6 for f in ("warm.mcap", "warm-cdr.mcap")]
        raw = chunks(out / "warm.mcap")
        cases = {
            "ours": lambda i: ours(out / f"ours{i}.mcap", capture),
            "ours, cdr": lambda i: ours(out / f"cdr{i}.mcap", capture, "cdr"),
            "per-value repr": lambda i: per_value_repr(out / f"repr{i}.mcap", capture),
            "json.dumps": lambda i: [json.dumps(r, separators=(",", ":")).encode() for r in rows],
            "orjson.dumps": lambda i: [orjson.dumps(rows[a : a + per_batch]) for a in range(0, len(rows), per_batch)],
            "compress": lambda i: [(compressor.compress(c), zlib.crc32(c)) for c in raw],
            "cdr records": lambda i: cdr(capture),
        }
        best = dict.fromkeys(cases, float("inf"))
        for i in range(args.repeat):
            for name, case in cases.items():
                gc.collect()
                gc.disable()  # as timeit does: no collection passes over the 300,000 dicts
                start = time.perf_counter()
                case(i)
                best[name] = min(best[name], time.perf_counter() - start)
                gc.enable()
    print(
        f"{messages:,} messages (60 s of {SCENARIO.stem} at 1 ms, {len(capture.channels)} channels), "
        f"{sum(map(len, raw)) / 1e6:.1f} MB of records; fastest of {args.repeat}"
    )
    print(f"{'':16} {'total s':>8} {'us/message':>11} {'x ours':>7}")
    for name, seconds in best.items():
        print(f"{name:16} {seconds:8.3f} {seconds / messages * 1e6:11.3f} {seconds / best['ours']:7.2f}")
    print(
        f"files: json {sizes[0]:.1f} MB, cdr {sizes[1]:.1f} MB; read back: "
        f"{'the same arrays, bit for bit' if same else 'DIFFERENT ARRAYS'}"
    )


if __name__ == "__main__":
    main()
