"""The runs of a sweep on a Dask cluster (dask.distributed).

By default a local cluster of ``workers`` processes, one thread each; with ``scheduler`` an
existing cluster with frictwin installed on each machine. A task is one run or, once runs have
been timed, as many as take ``TASK_SECONDS``, and only a few tasks per worker thread are queued,
so a Ctrl-C or a lost worker leaves little in flight. The client ships the FMUs its arms use as a
worker plugin, so workers run the very FMUs of the client without ``frictwin build``. A task lost
with its worker is sent again (``LOST_RETRIES``); a run that still fails is reported to ``done``.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import logging
import os
import signal
import threading
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import dask
from distributed.diagnostics.plugin import WorkerPlugin

from orchestrator import paths
from orchestrator.cosim.run.scenario import Scenario
from orchestrator.errors import UserError
from orchestrator.sweeps.interrupts import Interrupts
from orchestrator.sweeps.points import Point
from orchestrator.sweeps.worker import Outcome, Scoring, run_points

Task = tuple[Scenario, Point, Scoring]
#: the work of one task: the client's CPU per task (taken from the workers when they use every core)
#: spread over enough runs, little lost to a dead worker or Ctrl-C (docs/performance.md)
TASK_SECONDS = 1.0
MAX_BATCH = 64
LOST_RETRIES = 3  # a task whose result was lost with its worker (status "lost") is sent again
#: glibc's malloc in a local worker (the environment wins): a run's arrays come from the heap and
#: freed memory is kept for the next runs, instead of fresh pages every run (docs/performance.md)
MALLOC = {"MALLOC_MMAP_THRESHOLD_": "67108864", "MALLOC_TRIM_THRESHOLD_": "268435456"}
#: a local cluster's background work, which a sweep's runs compete with for CPU, made rare: no profiler,
#: ticks and monitors at 1-5 s (the dashboard still works; a worker over its memory limit is still restarted)
LOCAL_WORKER_CONFIG = {
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
}
SCHEDULER_TIMEOUT = 10.0  # seconds a --scheduler has to answer as a Dask scheduler
HANDSHAKE_BYTES = 1 << 20  # a scheduler's handshake is a few hundred bytes
CLOSE_SECONDS = 10  # seconds the local cluster has to close, its workers included
_SHIPPED: dict[str, Path] = {}  # shipment digest -> where this worker process wrote its FMUs


class Shipment:
    """The FMU files a sweep's scenarios need, by the path a worker writes them under."""

    def __init__(self, scenarios: list[Scenario]) -> None:
        self.files: dict[str, bytes] = {}
        self.explicit: dict[str, str] = {}  # an instance's own FMU path -> its key
        for s in scenarios:
            for inst in s.instances.values():
                if inst.fmu is not None:
                    data = Path(inst.fmu).read_bytes()
                    key = f"files/{hashlib.sha1(data).hexdigest()[:12]}/{Path(inst.fmu).name}"
                    self.files[key], self.explicit[str(inst.fmu)] = data, key
                    continue
                versions = {2} | ({inst.fmi_version} if inst.implementation == "fmu" else set())
                for v in versions:  # FMI 2 always: the study metrics read the models' descriptions from it
                    path = paths.model_fmu(inst.model, v)
                    if path.is_file():
                        self.files[f"fmi{v}/{inst.model}.fmu"] = path.read_bytes()
        digest = hashlib.sha1()
        for key in sorted(self.files):
            digest.update(key.encode() + hashlib.sha1(self.files[key]).digest())
        self.digest = digest.hexdigest()[:12]


class FmuPlugin(WorkerPlugin):
    """Writes a shipment's FMUs into a worker's local directory when the worker starts."""

    def __init__(self, files: dict[str, bytes], digest: str) -> None:
        self.files, self.digest = files, digest

    def setup(self, worker) -> None:
        root = Path(worker.local_directory) / f"frictwin-fmus-{self.digest}"
        for key, data in self.files.items():
            path = root / key
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        _SHIPPED[self.digest] = root


class IgnoreInterrupt(WorkerPlugin):
    """A local worker ignores SIGINT: the client stops the cluster on Ctrl-C."""

    def setup(self, worker) -> None:
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)


def remote_runs(batch: list[Task], digest: str, explicit: dict[str, str]) -> list[Outcome]:
    """``run_point`` on a worker for each run of a task (``run_points``), with the shipped FMUs in
    place of the client's paths."""
    root = _SHIPPED.get(digest)
    if root is None:
        raise RuntimeError(f"this worker has not received the sweep's FMUs (shipment {digest})")
    paths.FMU_DIR = root  # where this worker process finds the models' FMUs

    def shipped(scenario: Scenario) -> Scenario:
        if any(inst.fmu is not None for inst in scenario.instances.values()):
            scenario = copy.deepcopy(scenario)
            for inst in scenario.instances.values():
                if inst.fmu is not None:
                    inst.fmu = root / explicit[str(inst.fmu)]
        return scenario

    return run_points((shipped(scenario), point, scoring) for scenario, point, scoring in batch)


class Batches:
    """How many runs the next task takes: one until runs have been timed, then as many as fill
    about TASK_SECONDS (fewer near the end, so that every worker has a share)."""

    def __init__(self, total: int, threads: int) -> None:
        self.remaining, self.threads = total, max(1, threads)
        self.seconds, self.timed = 0.0, 0

    def observe(self, outcomes: list[Outcome]) -> None:
        self.seconds += sum(float(o.row["wall_s"]) for o in outcomes)
        self.timed += len(outcomes)

    def size(self) -> int:
        if not self.timed:
            return 1
        fill = int(TASK_SECONDS / max(self.seconds / self.timed, 1e-4))
        return max(1, min(fill, MAX_BATCH, self.remaining // (2 * self.threads)))


def check_scheduler(address: str, timeout: float = SCHEDULER_TIMEOUT) -> None:
    """UserError in one line unless a Dask scheduler answers at ``address`` (``tcp://`` or
    ``host:port``) within ``timeout`` seconds: it speaks first, a frame of its handshake, which an
    HTTP server or a silent peer does not send (dask's client would wait for ever)."""
    import socket

    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.protocol import loads
    from distributed.protocol.utils import unpack_frames

    where = f"--scheduler {address}"
    try:
        scheme, location = parse_address(address if "://" in address else f"tcp://{address}")
        if scheme != "tcp":
            return  # tls:// and others: their handshake is dask's own, checked as it connects
        host, port = parse_host_port(location)
    except ValueError as exc:
        raise UserError(f"{where}: not an address of a Dask scheduler, e.g. tcp://host:8786 ({exc})") from None
    try:
        with socket.create_connection((host, port), timeout=timeout) as sock:
            sock.settimeout(timeout)
            size = int.from_bytes(_read(sock, 8), "little")
            if size > HANDSHAKE_BYTES:
                raise ValueError(f"its first {size:,} bytes are no Dask handshake")
            message = loads(unpack_frames(_read(sock, size)))
            if not isinstance(message, dict) or "compression" not in message:
                raise ValueError("what it sent is no Dask handshake")
    except TimeoutError:
        raise UserError(f"{where}: no answer as a Dask scheduler within {timeout:g} s") from None
    except OSError as exc:
        raise UserError(f"{where}: cannot connect ({exc.strerror or exc})") from None
    except Exception as exc:  # noqa: BLE001 - whatever the bytes were, they are not Dask's
        raise UserError(f"{where}: does not speak Dask's protocol ({exc})") from None


def _read(sock, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = sock.recv(min(n - len(data), 1 << 16))
        if not chunk:
            raise ValueError(f"it closed the connection after {len(data)} bytes")
        data += chunk
    return data


@contextmanager
def client(workers: int, scheduler: str | None, stop: Interrupts | None = None) -> Iterator:
    """A dask.distributed client of a new local cluster, or of the cluster at ``scheduler``;
    ``stop``: the sweep's signal handler (a signal while the cluster starts ends it once started)."""
    from distributed import Client, LocalCluster

    stop = stop if stop is not None else Interrupts()
    if scheduler is not None:
        try:
            c = Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT:g}s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise UserError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        try:
            yield c
        finally:
            c.close()
        return
    # a terminal's Ctrl-C reaches the whole process group: the local workers, started with SIGINT
    # ignored (a disposition a new process keeps), leave it to this process to stop the cluster
    cluster = c = None
    try:
        with stop.held():
            previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
            try:
                environ = {f"distributed.nanny.pre-spawn-environ.{k}": os.environ.get(k, v) for k, v in MALLOC.items()}
                with dask.config.set({**LOCAL_WORKER_CONFIG, **environ}):
                    cluster = LocalCluster(
                        n_workers=workers,
                        threads_per_worker=1,
                        processes=True,
                        dashboard_address=":0",
                        silence_logs=logging.CRITICAL,
                    )  # its shutdown logs are no news
            finally:
                signal.signal(signal.SIGINT, previous)
            c = Client(cluster)
            c.register_plugin(IgnoreInterrupt(), name="frictwin-ignore-interrupt")  # also workers restarted later
        yield c
    finally:
        stop.ignore()  # the shutdown is not cut short: no worker is left behind
        if c is not None:
            c.close()
        if cluster is not None:
            cluster.close(timeout=CLOSE_SECONDS)


def _threads(c) -> int:
    return sum(w.get("nthreads", 1) for w in c.scheduler_info().get("workers", {}).values())


def execute(
    c, tasks: Iterator[Task], total: int, shipment: Shipment, done: Callable[[Point, Outcome | None, str], None]
) -> None:
    """Run the ``total`` tasks on the cluster of client ``c``; ``done(point, outcome, error)`` as each
    run ends (``outcome`` None and ``error`` the reason when the cluster could not run it)."""
    from distributed import as_completed

    c.register_plugin(FmuPlugin(shipment.files, shipment.digest), name=f"frictwin-fmus-{shipment.digest}")
    token = uuid.uuid4().hex[:8]
    threads = _threads(c)
    batches = Batches(total, threads)
    running: dict = {}
    finished = as_completed()

    def send(batch: list[Task], attempt: int = 0) -> None:
        future = c.submit(
            remote_runs,
            batch,
            shipment.digest,
            shipment.explicit,
            key=f"frictwin-{batch[0][1].run}-{len(batch)}-{token}-{attempt}",
            pure=False,
        )
        running[future] = (batch, attempt)
        finished.add(future)

    def submit() -> None:
        batch = list(itertools.islice(tasks, batches.size()))
        if batch:
            batches.remaining -= len(batch)
            send(batch)

    for _ in range(max(4, 3 * threads)):
        submit()
    try:
        for future in finished:
            batch, attempt = running.pop(future)
            points = [point for _, point, _ in batch]
            if future.status == "lost" and attempt < LOST_RETRIES:  # its result died with a worker
                future.release()
                send(batch, attempt + 1)
                continue
            if future.status == "finished":
                outcomes = future.result()
                batches.observe(outcomes)
                for point, outcome in zip(points, outcomes, strict=True):
                    done(point, outcome, "")
            else:
                exc = future.exception() if future.status == "error" else None
                for point in points:
                    done(point, None, f"{type(exc).__name__}: {exc}" if exc else f"task {future.status}")
            future.release()
            submit()
    except BaseException:
        c.cancel(list(running))
        raise
