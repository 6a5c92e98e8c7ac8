"""What a reuse session keys its kept slaves by (``cosim.reuse.instance_key``): the session
caches where a path resolves to, but a rebuilt or replaced FMU is still a new one; and the plans
it keeps from earlier runs, by their slaves, connections and recorded values."""

from __future__ import annotations

import os

from orchestrator.cosim.run.reuse import instance_key
from orchestrator.cosim.run.scenario import Instance


def test_a_rebuilt_or_replaced_fmu_is_a_new_one(tmp_path):
    """The file is stat-ed every run: a rewritten file (new size), or another file put in its
    place with the same size and time (new inode), changes the key; an untouched one keeps it."""
    fmu = tmp_path / "Model.fmu"
    fmu.write_bytes(b"one")
    inst = Instance(name="plant", fmu=fmu)
    resolved: dict = {}
    first = instance_key(inst, None, resolved)
    assert instance_key(inst, None, resolved) == first and resolved == {str(fmu): str(fmu.resolve())}
    assert instance_key(inst, None) == first  # the same key without the cache
    fmu.write_bytes(b"three")
    rebuilt = instance_key(inst, None, resolved)
    assert rebuilt != first
    other = tmp_path / "Other.fmu"
    other.write_bytes(b"three")
    st = os.stat(fmu)
    os.utime(other, ns=(st.st_atime_ns, st.st_mtime_ns))
    os.replace(other, fmu)
    replaced = instance_key(inst, None, resolved)
    assert replaced != rebuilt and replaced[2][1:3] == rebuilt[2][1:3]  # same size and time, another file


def test_a_link_pointed_at_another_file_is_a_new_one(tmp_path):
    a, b, link = tmp_path / "a.fmu", tmp_path / "b.fmu", tmp_path / "link.fmu"
    a.write_bytes(b"same")
    b.write_bytes(b"same")
    link.symlink_to(a)
    inst = Instance(name="plant", fmu=link)
    resolved: dict = {}
    before = instance_key(inst, None, resolved)
    link.unlink()
    link.symlink_to(b)
    assert instance_key(inst, None, resolved) != before


def _rows(scenario, session=None) -> tuple:
    """(status, recorded names, every sample's bits) of a run into memory."""
    from orchestrator.cosim.run.master import run
    from orchestrator.logs.memory_log import MemoryLog

    memory = MemoryLog()
    result = run(scenario, [memory], session=session)
    log = memory.log()
    return (
        str(result.status),
        {t: list(topic.fields) for t, topic in log.topics.items()},
        [(t, f, v.tobytes()) for t, topic in log.topics.items() for f, v in topic.fields.items()],
    )


def test_a_session_plans_again_when_the_connections_or_recorded_values_change():
    """A session keeps the plans of earlier runs by their slaves, connections and recorded values
    (``System._planned``): a run with other recorded values, the other coupling or a connection
    less equals a run with fresh instances, and each shape has its own plans."""
    from orchestrator.cosim.run import scenario as sc
    from orchestrator.cosim.run.reuse import Session
    from orchestrator.paths import SCENARIO_DIR

    def t1(record=None, coupling=None, drop=False):
        s = sc.load(SCENARIO_DIR / "t1-sine-ii.toml")
        sc.apply_overrides(s, stop_time=0.3)
        if record is not None:
            s.record = record
        if coupling is not None:
            s.coupling = coupling
        if drop:  # the plant's input left at its start value
            s.connections = [c for c in s.connections if c.target != ("plant", "u")]
        return s

    variants = [{}, {"record": {"plant": ["x1"], "observer": ["x2_hat"]}}, {"coupling": "jacobi"}, {"drop": True}, {}]
    with Session() as session:
        got = [_rows(t1(**v), session) for v in variants]
        # one layout has both couplings' plans: three shapes
        assert len(session.layouts) == 3 and session.reused == 4 * (len(variants) - 1)
    for v, g in zip(variants, got, strict=True):
        assert g == _rows(t1(**v)), v
    assert got[1][1] == {"/plant": ["x1"], "/observer": ["x2_hat"]} and got[0][2] != got[3][2]
