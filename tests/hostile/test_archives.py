"""Hostile archives (issue 28): an SSP whose component sources lead outside it (``..``, absolute
paths, URIs, backslashes, symbolic links in an SSD's folder), with or without a decoy member of
that name; an SSP whose members unpack to far more than they hold; and what an export leaves
when it fails or is killed (nothing in the temporary folder, nothing for long beside the output).
Each refusal is one line and exit 2, nothing left behind (``tests/support/hostile.py``)."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from orchestrator.paths import ROOT, SCENARIO_DIR
from tests.support.hostile import Case, check, frictwin, in_process, names

T1 = SCENARIO_DIR / "t1-sine-ii.toml"
SSP: dict[str, Path] = {}
SENSOR = 'source="resources/Sensor.fmu"'


@pytest.fixture(scope="module", autouse=True)
def exported(tmp_path_factory):
    """T1 as an SSP archive (its components are resources/<Model>.fmu)."""
    path = tmp_path_factory.mktemp("ssp") / "t1.ssp"
    code, _, err = in_process("export-ssp", T1, "-o", path)
    assert code == 0, err
    SSP["t1"] = path


def ssp_with(tmp: Path, source: str, decoy: str | None = None, extra: dict[str, bytes] | None = None) -> Path:
    """T1's SSP with the Sensor's source replaced, a decoy member holding the Sensor FMU, and
    other members added."""
    path = tmp / "e.ssp"
    with zipfile.ZipFile(SSP["t1"]) as z, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as out:
        for info in z.infolist():
            data = z.read(info)
            if info.filename == "SystemStructure.ssd":
                data = data.replace(SENSOR.encode(), f'source="{source}"'.encode())
            out.writestr(info.filename, data)
        if decoy:
            out.writestr(zipfile.ZipInfo(decoy), z.read("resources/Sensor.fmu"))
        for name, data in (extra or {}).items():
            out.writestr(name, data)
    return path


def folder_with(tmp: Path, links: dict[str, str], ssd: tuple[str, str] | None = None) -> Path:
    """T1's SSP unpacked into a folder, with members replaced by symbolic links and the SSD edited."""
    folder = tmp / "sys"
    with zipfile.ZipFile(SSP["t1"]) as z:
        z.extractall(folder)
    outside = tmp / "outside"
    outside.mkdir()
    (outside / "x.fmu").write_bytes((folder / "resources" / "Sensor.fmu").read_bytes())
    (outside / "x.ssv").write_bytes((folder / "resources" / "params.ssv").read_bytes())
    for name, target in links.items():
        (folder / name).unlink(missing_ok=True)
        (folder / name).symlink_to(target.format(outside=outside))
    if ssd:
        text = (folder / "SystemStructure.ssd").read_text()
        (folder / "SystemStructure.ssd").write_text(text.replace(*ssd))
    return folder


def run(path: Path, tmp: Path) -> list:
    return ["run", path, "--stop-time", "0.1", "-o", tmp / "out.mcap"]


OUTSIDE = "an SSP's files must be relative paths inside its archive"
LINKED = "(through a symbolic link, to "
BOMB = b"\0" * (50 << 20)  # 50 MiB of zeros: about 50 kB deflated, 1000:1

CASES = [
    Case(
        "source ../../outside with a decoy",
        lambda t: run(ssp_with(t, "../../outside/x.fmu", "../../outside/x.fmu"), t),
        2,
        "zip entry '../../outside/x.fmu' climbs out of the archive with '..'; refused",
    ),
    Case(
        "source ../x.fmu",
        lambda t: run(ssp_with(t, "../x.fmu"), t),
        2,
        f"source '../x.fmu' climbs out with '..'; {OUTSIDE}",
    ),
    Case(
        "source resources/../../x.fmu",
        lambda t: run(ssp_with(t, "resources/../../x.fmu"), t),
        2,
        "climbs out with '..'",
    ),
    Case(
        "an absolute source with a decoy",
        lambda t: run(ssp_with(t, "/tmp/outside/x.fmu", "/tmp/outside/x.fmu"), t),
        2,
        "zip entry '/tmp/outside/x.fmu' is an absolute path; refused",
    ),
    Case(
        "an absolute source",
        lambda t: run(ssp_with(t, str(SCENARIO_DIR.parent / "x.fmu")), t),
        2,
        f"is absolute (a path or a URI); {OUTSIDE}",
    ),
    Case("a file: URI source", lambda t: run(ssp_with(t, "file:///tmp/x.fmu"), t), 2, "is absolute (a path or a URI)"),
    Case("a backslash source", lambda t: run(ssp_with(t, "..\\\\x.fmu"), t), 2, "holds a backslash"),
    Case(
        "a member that is a zip bomb",
        lambda t: run(ssp_with(t, "resources/Sensor.fmu", extra={"resources/big.bin": BOMB}), t),
        2,
        "zip entry 'resources/big.bin' unpacks",
    ),
    Case(
        "the named FMU is a zip bomb",
        lambda t: run(ssp_with(t, "resources/bomb.fmu", extra={"resources/bomb.fmu": BOMB}), t),
        2,
        "zip entry 'resources/bomb.fmu' unpacks",
    ),
    Case(
        "a folder's FMU is a link outside",
        lambda t: run(folder_with(t, {"resources/Sensor.fmu": "{outside}/x.fmu"}), t),
        2,
        "source 'resources/Sensor.fmu' leads out of the folder",
    ),
    Case(
        "a folder's resources are a link outside",
        lambda t: run(folder_with(t, {"out": "{outside}"}, (SENSOR, 'source="out/x.fmu"')), t),
        2,
        "source 'out/x.fmu' leads out of the folder",
    ),
    Case(
        "a folder's SSV is a link outside",
        lambda t: run(folder_with(t, {"resources/params.ssv": "{outside}/x.ssv"}), t),
        2,
        "source 'resources/params.ssv' leads out of the folder",
    ),
    Case(
        "a folder's SSV is a link to /etc/passwd",
        lambda t: run(folder_with(t, {"resources/params.ssv": "/etc/passwd"}), t),
        2,
        f"{LINKED}/etc/passwd)",
    ),
    Case(
        "an SSP that is a FIFO",
        lambda t: os.mkfifo(t / "f.ssp") or run(t / "f.ssp", t),
        2,
        "f.ssp: not an SSP archive (not a zip file)",
    ),
    Case(
        "an SSP that is /dev/zero",
        lambda t: (t / "z.ssp").symlink_to("/dev/zero") or run(t / "z.ssp", t),
        2,
        "z.ssp: not an SSP archive (not a zip file)",
    ),
]


def ssp_edit(
    tmp: Path,
    ssd=None,
    drop: tuple[str, ...] = (),
    extra: dict[str, bytes] | None = None,
    member=None,
) -> Path:
    """T1's SSP rebuilt: the SSD's text through ``ssd``, members dropped, members added (raw
    bytes), and each member's ZipInfo through ``member`` (a symbolic link's mode, a lying size)."""
    path = tmp / "e.ssp"
    with zipfile.ZipFile(SSP["t1"]) as z, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as out:
        for info in z.infolist():
            if info.filename in drop:
                continue
            data = z.read(info)
            if info.filename == "SystemStructure.ssd" and ssd:
                data = ssd(data.decode()).encode()
            new = zipfile.ZipInfo(info.filename, info.date_time)
            new.compress_type = zipfile.ZIP_DEFLATED
            if member:
                member(new)
            out.writestr(new, data)
        for name, data in (extra or {}).items():
            out.writestr(name, data)
    return path


def doctype(entities: str):
    """An SSD with a DOCTYPE of ``entities`` and the system's name replaced by ``&z;``."""
    return lambda text: text.replace(
        "<ssd:SystemStructureDescription",
        f"<!DOCTYPE ssd:SystemStructureDescription [{entities}]>\n<ssd:SystemStructureDescription",
        1,
    ).replace('<ssd:System name="t1-sine-ii"', '<ssd:System name="&z;"', 1)


LAUGHS = (
    '<!ENTITY a "aaaaaaaaaa">'
    + "".join(f'<!ENTITY {b} "{("&" + a + ";") * 10}">' for a, b in zip("abcdefgh", "bcdefghi", strict=True))
    + '<!ENTITY z "&i;">'
)  # 10^9 characters


def link_member(tmp: Path) -> Path:
    """T1's SSP whose Sensor FMU is a symbolic link member to /etc/passwd (Unix mode S_IFLNK
    in its external attributes, the target as its bytes, as ``zip --symlinks`` stores it)."""
    path = ssp_edit(tmp, drop=("resources/Sensor.fmu",))
    info = zipfile.ZipInfo("resources/Sensor.fmu")
    info.external_attr = 0o120777 << 16
    with zipfile.ZipFile(path, "a") as z:
        z.writestr(info, "/etc/passwd")
    return path


def stored_ssd(tmp: Path, size: int) -> Path:
    """T1's SSP whose SSD is ``size`` bytes stored without compression (a comment pads it)."""
    path = ssp_edit(tmp, drop=("SystemStructure.ssd",))
    with zipfile.ZipFile(SSP["t1"]) as z:
        ssd = z.read("SystemStructure.ssd")
    end = b"</ssd:SystemStructureDescription>"
    pad = size - len(ssd) - len(b"<!---->")
    with zipfile.ZipFile(path, "a", zipfile.ZIP_STORED) as z:
        z.writestr("SystemStructure.ssd", ssd.replace(end, b"<!--" + b" " * pad + b"-->" + end))
    return path


def truncated(tmp: Path) -> Path:
    path = tmp / "e.ssp"
    path.write_bytes(SSP["t1"].read_bytes()[: SSP["t1"].stat().st_size // 2])
    return path


def corrupt_crc(tmp: Path) -> Path:
    """T1's SSP with one byte of the Sensor FMU's compressed data flipped (the directory intact)."""
    path = tmp / "e.ssp"
    data = bytearray(SSP["t1"].read_bytes())
    with zipfile.ZipFile(SSP["t1"]) as z:
        info = z.getinfo("resources/Sensor.fmu")
    at = info.header_offset + 30 + len(info.filename) + len(info.extra) + info.compress_size // 2
    data[at] ^= 0xFF
    path.write_bytes(bytes(data))
    return path


def ssd_file(tmp: Path, source: str) -> Path:
    """T1's SSP unpacked, run as its .ssd file, with the Sensor's source replaced."""
    folder = folder_with(tmp, {}, (SENSOR, f'source="{source}"'))
    return folder / "SystemStructure.ssd"


CASES += [
    Case("source %2e%2e/x.fmu", lambda t: run(ssp_with(t, "%2e%2e/x.fmu"), t), 2, "is not in the archive"),
    Case("source ./../x.fmu", lambda t: run(ssp_with(t, "./../x.fmu"), t), 2, "climbs out with '..'"),
    Case("source an http: URI", lambda t: run(ssp_with(t, "http://evil.example/x.fmu"), t), 2, "is absolute"),
    Case("source a Windows drive", lambda t: run(ssp_with(t, "C:/x.fmu"), t), 2, "is absolute (a path or a URI)"),
    Case("an empty source", lambda t: run(ssp_with(t, ""), t), 2, "source '' is empty"),
    Case("a source of spaces", lambda t: run(ssp_with(t, "   "), t), 2, "is empty"),
    Case("source a missing member", lambda t: run(ssp_with(t, "resources/none.fmu"), t), 2, "is not in the archive"),
    Case("source a folder member", lambda t: run(ssp_with(t, "resources"), t), 2, "is not in the archive"),
    Case(
        "a decoy member named ../x.fmu only",
        lambda t: run(ssp_with(t, "resources/Sensor.fmu", "../x.fmu"), t),
        2,
        "zip entry '../x.fmu' climbs out of the archive with '..'",
    ),
    Case(
        "a decoy member with a drive",
        lambda t: run(ssp_with(t, "resources/Sensor.fmu", "C:x.fmu"), t),
        2,
        "zip entry 'C:x.fmu' names a drive; refused",
    ),
    Case(
        "a member that is a symbolic link to /etc/passwd",
        lambda t: run(link_member(t), t),
        2,
        "Sensor.fmu is not an FMU (not a zip archive)",
    ),
    Case("a truncated SSP", lambda t: run(truncated(t), t), 2, "e.ssp: not an SSP archive (not a zip file)"),
    Case("an empty SSP file", lambda t: text_file(t, "e.ssp", b"") and run(t / "e.ssp", t), 2, "not an SSP archive"),
    Case(
        "an SSP of junk",
        lambda t: text_file(t, "e.ssp", b"PK\x03\x04" + b"\x00" * 64) and run(t / "e.ssp", t),
        2,
        "not an SSP archive",
    ),
    Case(
        "an SSP without its SSD", lambda t: run(ssp_edit(t, drop=("SystemStructure.ssd",)), t), 2, "SystemStructure.ssd"
    ),
    Case(
        "an SSD that is no XML",
        lambda t: run(ssp_edit(t, ssd=lambda x: "not xml <"), t),
        2,
        "SystemStructure.ssd is not XML",
    ),
    Case(
        "an SSD with an external entity (XXE)",
        lambda t: run(ssp_edit(t, ssd=doctype('<!ENTITY z SYSTEM "file:///etc/passwd">')), t),
        2,
        "SystemStructure.ssd is not XML (",
    ),
    Case(
        "an SSD with a billion laughs",
        lambda t: run(ssp_edit(t, ssd=doctype(LAUGHS)), t),
        2,
        "SystemStructure.ssd is not XML (",
    ),
    Case(
        "an SSD of 20 MiB of spaces",
        lambda t: run(
            ssp_edit(
                t,
                ssd=lambda x: x.replace(
                    "</ssd:SystemStructureDescription>",
                    "<!--" + " " * (20 << 20) + "-->\n</ssd:SystemStructureDescription>",
                ),
            ),
            t,
        ),
        2,
        "to 20.0 MiB (more than 200:1); refused as a zip bomb",
    ),
    Case(
        "an SSD of 65 MiB, stored",
        lambda t: run(stored_ssd(t, 65 << 20), t),
        2,
        "SystemStructure.ssd is 68157440 bytes, more than the 67108864 frictwin reads; refused",
    ),
    Case(
        "an SSV that is no XML",
        lambda t: run(ssp_edit(t, drop=("resources/params.ssv",), extra={"resources/params.ssv": b"<"}), t),
        2,
        "params.ssv",
    ),
    Case(
        "the named FMU is no zip",
        lambda t: run(ssp_edit(t, drop=("resources/Sensor.fmu",), extra={"resources/Sensor.fmu": b"not a zip"}), t),
        2,
        "Sensor.fmu",
    ),
    Case(
        "the named FMU is an SSP",
        lambda t: run(
            ssp_edit(t, drop=("resources/Sensor.fmu",), extra={"resources/Sensor.fmu": SSP["t1"].read_bytes()}), t
        ),
        2,
        "Sensor.fmu",
    ),
    Case(
        "an FMU inside whose entry climbs out",
        lambda t: run(ssp_edit(t, drop=("resources/Sensor.fmu",), extra={"resources/Sensor.fmu": slipping_fmu()}), t),
        2,
        "zip entry '../../evil.txt' climbs out of the archive with '..'",
    ),
    Case("a damaged FMU member (bad CRC)", lambda t: run(corrupt_crc(t), t), 2, "Sensor.fmu"),
    Case("an .ssd file's source ../x.fmu", lambda t: run(ssd_file(t, "../x.fmu"), t), 2, "climbs out with '..'"),
    Case("an .ssd file's absolute source", lambda t: run(ssd_file(t, "/etc/passwd"), t), 2, "is absolute"),
    Case("a folder's missing source", lambda t: run(folder_with(t, {}, (SENSOR, 'source="x.fmu"')), t), 2, "x.fmu"),
]


def text_file(tmp: Path, name: str, data: bytes) -> Path:
    (tmp / name).write_bytes(data)
    return tmp / name


def copy_of(tmp: Path) -> Path:
    path = tmp / "e.ssp"
    path.write_bytes(SSP["t1"].read_bytes())
    return path


def slipping_fmu() -> bytes:
    """The Sensor FMU with an entry ``../../evil.txt`` added."""
    import io

    buffer = io.BytesIO()
    with zipfile.ZipFile(SSP["t1"]) as z, zipfile.ZipFile(buffer, "w") as out:
        inner = zipfile.ZipFile(io.BytesIO(z.read("resources/Sensor.fmu")))
        for info in inner.infolist():
            out.writestr(info, inner.read(info))
        out.writestr("../../evil.txt", b"evil")
    return buffer.getvalue()


@pytest.mark.parametrize("case", CASES, ids=names(CASES))
def test_hostile_archive(tmp_path, case, monkeypatch):
    monkeypatch.setenv("FRICTWIN_CACHE", str(tmp_path / "cache"))
    check(case, tmp_path)
    for path in (tmp_path / "cache").rglob("*"):  # only whole FMUs, each under its sha256
        assert not path.name.startswith("."), f"left in the FMU cache: {path}"
        if path.is_file():
            assert hashlib.sha256(path.read_bytes()).hexdigest() == path.parent.name, path


def test_an_extraction_left_by_a_killed_process_is_removed(tmp_path, monkeypatch):
    """An SSP's FMU half copied into the cache by a process that is gone (``.<pid>.*.part``) is
    removed by the next run; one of a live process is kept."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("FRICTWIN_CACHE", str(cache))
    (cache / "ssp").mkdir(parents=True)
    dead = subprocess.Popen([sys.executable, "-c", ""])
    dead.wait()
    (cache / "ssp" / f".{dead.pid}.abc.part").write_bytes(b"half")
    (cache / "ssp" / f".{os.getpid()}.def.part").write_bytes(b"ours")
    code, _, err = in_process(*run(SSP["t1"], tmp_path))
    assert code == 0, err
    left = sorted(p.name for p in (cache / "ssp").iterdir() if p.name.startswith("."))
    assert left == [f".{os.getpid()}.def.part"]


def test_export_fmu_builds_beside_the_output_and_a_killed_one_is_cleaned(tmp_path):
    """export-fmu builds its container beside the output, never in the temporary folder (here
    its own, TMPDIR); killed while it builds, what it left (``.x.fmu.<pid>.*``) is removed by
    the next export to that output."""
    scratch, out = tmp_path / "tmp", tmp_path / "x.fmu"
    scratch.mkdir()
    env = {**os.environ, "TMPDIR": str(scratch)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "orchestrator", "export-fmu", str(T1), "-o", str(out)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    work = tmp_path / f".x.fmu.{proc.pid}.build"
    deadline = time.time() + 60
    while not (work.exists() or any(scratch.iterdir())) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    if proc.returncode != -signal.SIGKILL:
        pytest.skip("the export finished before it could be killed")
    assert not list(scratch.iterdir()), "nothing in the temporary folder"
    done = frictwin("export-fmu", T1, "-o", out, env=env)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tmp", "x.fmu"]
    assert not list(scratch.iterdir())
    assert zipfile.ZipFile(out).testzip() is None


def test_a_failed_export_fmu_leaves_nothing(tmp_path):
    """The container cannot be written (its folder is a file's name below a file): one line,
    nothing beside it, nothing in the temporary folder."""
    (tmp_path / "f").write_text("a file\\n")
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    code, _, err = in_process("export-fmu", T1, "-o", tmp_path / "f" / "x.fmu", tmpdir=scratch)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f", "tmp"] and not list(scratch.iterdir())


@pytest.mark.slow
def test_a_killed_table_export_leaves_nothing_in_temp_for_long(tmp_path):
    """export-ssp of a scenario with a table instance stages the table's FMU in the temporary
    folder (``frictwin-table-*.<pid>.*``); killed there, what it left is removed by the next
    export, which leaves nothing itself."""
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    env = {**os.environ, "TMPDIR": str(scratch)}
    replay = SCENARIO_DIR / "twin-replay-sines-ii.toml"
    command = [sys.executable, "-m", "orchestrator", "export-ssp", str(replay), "-o", str(tmp_path / "a.ssp")]
    proc = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 60
    while not any(scratch.iterdir()) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    if proc.returncode != -signal.SIGKILL:
        pytest.skip("the export finished before it could be killed")
    assert all(p.name.startswith("frictwin-table-") and f".{proc.pid}." in p.name for p in scratch.iterdir())
    done = frictwin("export-ssp", replay, "-o", tmp_path / "b.ssp", env=env)
    assert done.returncode == 0, done.stderr
    assert not list(scratch.iterdir()), sorted(p.name for p in scratch.iterdir())
    assert not (tmp_path / "a.ssp").exists() and zipfile.ZipFile(tmp_path / "b.ssp").testzip() is None


def test_scratch_folders_of_processes_gone_are_removed(tmp_path, monkeypatch):
    """``scratch_folder`` removes the ``frictwin-*.<pid>.*`` folders of dead processes, of any
    prefix; it keeps those of live ones, links, files and other names."""
    from orchestrator.files import scratch_folder

    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    dead = subprocess.Popen([sys.executable, "-c", ""])
    dead.wait()
    for name in (f"frictwin-check.{dead.pid}.a", f"frictwin-table-fmu.{dead.pid}.b", f"frictwin-x.{os.getpid()}.c"):
        (tmp_path / name / "sub").mkdir(parents=True)
    (tmp_path / "target").mkdir()
    (tmp_path / f"frictwin-link.{dead.pid}.d").symlink_to(tmp_path / "target")
    (tmp_path / f"frictwin-file.{dead.pid}.e").write_text("x")
    (tmp_path / f"frictwin-sweep-{dead.pid}").mkdir()
    made = scratch_folder("table-stage")
    assert made.name.startswith(f"frictwin-table-stage.{os.getpid()}.") and made.is_dir()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [
            made.name,
            f"frictwin-x.{os.getpid()}.c",
            "target",
            f"frictwin-link.{dead.pid}.d",
            f"frictwin-file.{dead.pid}.e",
            f"frictwin-sweep-{dead.pid}",
        ]
    )
