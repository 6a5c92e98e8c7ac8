"""The FMU cache's trust rules (issue 28): a private folder, checked on every use, entries verified
against their manifest and replaced when damaged. Real folders with real owners and modes; the
expectations are the FMU archive's own bytes (zipfile, hashlib) and the run's exit code."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import stat
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from orchestrator.cosim.fmi import cache
from orchestrator.errors import UserError
from orchestrator.paths import FMU_DIR, ROOT

SENSOR = FMU_DIR / "fmi2" / "Sensor.fmu"
OTHER_UID = 65534  # nobody


def members(fmu: Path) -> dict[str, str]:
    """sha256 of every file of the archive, by its path."""
    with zipfile.ZipFile(fmu) as zf:
        return {i.filename: hashlib.sha256(zf.read(i)).hexdigest() for i in zf.infolist() if not i.is_dir()}


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.fixture
def private(tmp_path, monkeypatch) -> Path:
    folder = tmp_path / "cache"
    monkeypatch.setenv("FRICTWIN_CACHE", str(folder))
    return folder


def unpacked(fmu: Path = SENSOR) -> Path:
    folder, release = cache.unpack(fmu)
    release()
    return folder


def test_the_default_cache_is_created_private_in_the_user_cache_folder(tmp_path, monkeypatch):
    monkeypatch.delenv("FRICTWIN_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    os.umask(old := os.umask(0o022))  # a usual umask would give 0755
    try:
        folder = unpacked()
    finally:
        os.umask(old)
    assert folder.parent == tmp_path / "xdg" / "frictwin" / "fmus"
    assert mode(folder.parent) == 0o700 and mode(folder.parent.parent) == 0o700


def test_an_entry_holds_a_manifest_of_every_file_of_the_fmu(private):
    folder = unpacked()
    manifest = json.loads((folder / cache.MANIFEST).read_text())
    assert folder.name == manifest["fmu"] == hashlib.sha256(SENSOR.read_bytes()).hexdigest()
    assert manifest["files"] == members(SENSOR)  # our FMUs ship their binary: nothing compiled


@pytest.mark.parametrize(
    "damage",
    [
        pytest.param(lambda f: (f / "modelDescription.xml").write_text("<fmiModelDescription/>"), id="changed"),
        pytest.param(lambda f: next(f.glob("binaries/*/*.so")).unlink(), id="missing"),
        pytest.param(lambda f: (f / cache.MANIFEST).unlink(), id="no-manifest"),
        pytest.param(lambda f: (f / cache.MANIFEST).write_text('{"fmu": "0", "files": {}}'), id="other-fmu"),
    ],
)
def test_a_damaged_entry_is_replaced_before_use(private, damage):
    folder = unpacked()
    damage(folder)
    assert not cache.intact(folder, folder.name)
    assert unpacked() == folder
    with zipfile.ZipFile(SENSOR) as zf:
        for name, sha in members(SENSOR).items():
            assert hashlib.sha256((folder / name).read_bytes()).hexdigest() == sha, name
            assert (folder / name).read_bytes() == zf.read(name)
    assert [p.name for p in private.iterdir()] == [folder.name]  # nothing left aside, no temporary folder


def test_a_symlink_in_place_of_a_file_is_damage(private, tmp_path):
    folder = unpacked()
    md = folder / "modelDescription.xml"
    (tmp_path / "copy.xml").write_bytes(md.read_bytes())  # same content, but not a file of the entry
    md.unlink()
    md.symlink_to(tmp_path / "copy.xml")
    assert not cache.intact(folder, folder.name)
    unpacked()
    assert not md.is_symlink()


def refusal(cache_folder: Path, tmp_path: Path) -> subprocess.CompletedProcess:
    """``frictwin run`` of a shipped scenario with the FMU cache at ``cache_folder``."""
    env = {**os.environ, "FRICTWIN_CACHE": str(cache_folder)}
    out = tmp_path / "o.mcap"
    done = subprocess.run(
        [sys.executable, "-m", "orchestrator", "run", "t1-sine-ii", "-o", str(out), "--stop-time", "0.1"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=120,
    )
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert lines[0].startswith("frictwin: error: ") and f"{cache_folder}: refusing the FMU cache: " in lines[0], lines[
        0
    ]
    assert not out.exists() and not [p for p in cache_folder.iterdir()]  # nothing unpacked into it
    return done


@pytest.mark.parametrize(("bits", "who"), [(0o777, "others"), (0o770, "its group"), (0o702, "others")])
def test_a_cache_writable_by_others_is_refused_in_one_line(tmp_path, bits, who):
    folder = tmp_path / "shared-cache"
    folder.mkdir()
    folder.chmod(bits)
    assert f"it is writable by {who} (mode {bits:o})" in refusal(folder, tmp_path).stderr


def test_a_cache_of_another_user_is_refused_in_one_line(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("giving a folder to another user needs root")
    folder = tmp_path / "their-cache"
    folder.mkdir(mode=0o700)
    os.chown(folder, OTHER_UID, OTHER_UID)
    assert f"it belongs to uid {OTHER_UID}, not to you (uid 0)" in refusal(folder, tmp_path).stderr


def test_a_cache_inside_a_folder_others_can_write_is_refused_unless_sticky(tmp_path, monkeypatch):
    parent = tmp_path / "open"
    parent.mkdir()
    parent.chmod(0o777)
    folder = parent / "cache"
    folder.mkdir(mode=0o700)
    assert f"{parent} is writable by others (mode 777)" in refusal(folder, tmp_path).stderr
    parent.chmod(0o1777)  # as /tmp: nobody else can rename our folder out of it
    monkeypatch.setenv("FRICTWIN_CACHE", str(folder))
    assert unpacked().parent == folder


def test_the_trust_rules_are_checked_on_every_use(private):
    unpacked()  # created and trusted
    private.chmod(0o757)  # loosened afterwards
    with pytest.raises(UserError, match="writable by others"):
        cache.unpack(SENSOR)
    private.chmod(0o700)
    assert unpacked().parent == private


# -- checked once per process while the files' stat stays (cache._INTACT, cache._KEYS) -------------


@pytest.fixture
def settled(private, monkeypatch):
    """``wait()`` makes what was written so far old enough to be checked once (``SETTLE_NS``
    shortened: this filesystem keeps nanosecond timestamps), and ``hashed`` counts the files read."""
    import time

    monkeypatch.setattr(cache, "SETTLE_NS", 100_000_000)
    hashed = []
    real = cache.digest
    monkeypatch.setattr(cache, "digest", lambda path: hashed.append(path) or real(path))
    return lambda: time.sleep(0.15), hashed


def test_a_settled_entry_is_hashed_once_and_a_change_in_place_is_still_seen(settled):
    wait, hashed = settled
    folder = unpacked()
    wait()
    unpacked()  # hashed, and now remembered
    hashed.clear()
    assert unpacked() == folder and hashed == []  # neither the FMU file nor the entry read again
    md = folder / "modelDescription.xml"
    original = md.read_bytes()
    with open(md, "r+b") as f:  # same size, same inode: only the content (and ctime) changes
        f.write(b"<" * 16)
    assert md.stat().st_size == len(original) and not cache.intact(folder, folder.name)
    assert unpacked() == folder and md.read_bytes() == original


def test_a_settled_entry_replaced_by_a_planted_one_is_refused(settled, tmp_path):
    wait, _ = settled
    folder = unpacked()
    wait()
    assert cache.intact(folder, folder.name)  # remembered
    planted = tmp_path / "planted"
    shutil.copytree(folder, planted)
    (planted / "modelDescription.xml").write_text("<fmiModelDescription/>")  # the manifest says otherwise
    os.rename(folder, tmp_path / "away")
    os.rename(planted, folder)  # the same names, sizes and manifest, other files
    assert not cache.intact(folder, folder.name)
    assert unpacked() == folder
    assert (folder / "modelDescription.xml").read_bytes() == zipfile.ZipFile(SENSOR).read("modelDescription.xml")


def test_an_fmu_file_changed_in_place_between_two_uses_is_read_again(settled, tmp_path):
    wait, _ = settled
    fmu = tmp_path / "Sensor.fmu"
    fmu.write_bytes(SENSOR.read_bytes())
    first = unpacked(fmu)
    wait()
    assert unpacked(fmu) == first  # remembered
    data = bytearray(fmu.read_bytes())
    with zipfile.ZipFile(fmu) as zf:
        offset = zf.getinfo("modelDescription.xml").header_offset + 10  # its local header's time
    data[offset] ^= 0x01  # the same size and inode, still a valid archive, another sha256
    with open(fmu, "r+b") as f:
        f.write(data)
    second = unpacked(fmu)
    assert second.name == hashlib.sha256(bytes(data)).hexdigest() != first.name
    with open(fmu, "r+b") as f:
        f.write(b"not a zip".ljust(len(data), b"\0"))
    with pytest.raises(UserError, match="not an FMU"):
        cache.unpack(fmu)
