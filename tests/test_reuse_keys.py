"""What a reuse session keys its kept slaves by (``cosim.reuse.instance_key``): the session
caches where a path resolves to, but a rebuilt or replaced FMU is still a new one."""

from __future__ import annotations

import os
from types import SimpleNamespace

from orchestrator.cosim.reuse import instance_key


def test_a_rebuilt_or_replaced_fmu_is_a_new_one(tmp_path):
    """The file is stat-ed every run: a rewritten file (new size), or another file put in its
    place with the same size and time (new inode), changes the key; an untouched one keeps it."""
    fmu = tmp_path / "Model.fmu"
    fmu.write_bytes(b"one")
    inst = SimpleNamespace(name="plant", table=None, implementation="fmu", fmu=fmu, interface=None, tolerance=None)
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
    inst = SimpleNamespace(name="plant", table=None, implementation="fmu", fmu=link, interface=None, tolerance=None)
    resolved: dict = {}
    before = instance_key(inst, None, resolved)
    link.unlink()
    link.symlink_to(b)
    assert instance_key(inst, None, resolved) != before
