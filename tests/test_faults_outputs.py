"""One output rule for every command (cosim/output.py): each command that writes is refused
before its work starts, with exit 2 and one line naming the path and the reason, when its
target is a folder where a file is wanted (or a file where a folder is), a file that is not
what it writes (kept byte-identical), in a read-only folder, below a file, or on a full disk;
and nothing else in the folder changes.

Read-only folders: the tests run as root, where permission bits do not stop a write, so the
folder is a read-only bind mount (``mount --bind`` + ``remount,ro``); not root: ``chmod
0o500``.  Full disks: a 1 MiB tmpfs (``mount -t tmpfs``) filled to one free page, so the
check passes and the write itself meets ENOSPC (and, for one case, filled to none, which the
check finds).  Without permission to mount these cases are skipped, saying so.
"""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from cosim import cli
from cosim import output as O
from cosim.errors import DiskFullError, OutputError

ROOT = Path(__file__).resolve().parent.parent
SINGLE = ROOT / "scenarios" / "single_arm_step.toml"
FOREIGN = b"my own notes, not something rifi wrote\n"

pytestmark = pytest.mark.usefixtures("fmus_built")


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A short run's MCAP (in-process, no log writer process) and a one-point sweep file."""
    from cosim.scenario import Scenario
    from cosim.sim.master import run
    d = tmp_path_factory.mktemp("inputs")
    res = run(Scenario.load(SINGLE).with_values({"stop_time": 0.2}), out=d / "good.mcap",
              history=False)
    assert res.status == "completed", res.message
    sweep = d / "one.toml"
    sweep.write_text(f'scenario = "{SINGLE}"\n[set]\nstop_time = 0.15\n'
                     '[grid]\n"arm1.kappa" = [0.9]\n')
    return {"mcap": d / "good.mcap", "sweep": sweep}


def _mount(*args):
    return subprocess.run(["mount", *args], capture_output=True, text=True).returncode == 0


def _umount(d):
    if subprocess.run(["umount", str(d)], capture_output=True).returncode:
        subprocess.run(["umount", "-l", str(d)], capture_output=True)


@pytest.fixture
def readonly(tmp_path):
    """A folder no file can be created in (its content: one file)."""
    src, d = tmp_path / "ro_src", tmp_path / "ro"
    src.mkdir()
    (src / "kept.txt").write_bytes(FOREIGN)
    if os.geteuid() != 0:
        src.chmod(0o500)
        yield src
        src.chmod(0o700)
        return
    d.mkdir()
    if not (_mount("--bind", str(src), str(d)) and _mount("-o", "remount,bind,ro", str(d))):
        _umount(d)
        pytest.skip("root, and mounting is not permitted: permission bits do not stop root, "
                    "so there is no read-only folder to test with")
    yield d
    _umount(d)


@pytest.fixture
def disk(tmp_path):
    """A 1 MiB tmpfs; fill(disk, free_pages) fills it."""
    d = tmp_path / "disk"
    d.mkdir()
    if os.geteuid() != 0 or not _mount("-t", "tmpfs", "-o", "size=1m", "tmpfs", str(d)):
        pytest.skip("mounting a small tmpfs is not permitted here: no full disk to test with")
    yield d
    _umount(d)


def fill(d, free_pages=1):
    """Fill the file system of d up to free_pages pages (4 KiB) left."""
    f = d / "filler"
    fd = os.open(f, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    try:
        while True:
            os.write(fd, b"\0" * 65536)
    except OSError:
        pass
    finally:
        os.close(fd)
    page = 4096
    os.truncate(f, max(0, (f.stat().st_size // page - free_pages) * page))
    assert os.statvfs(d).f_bfree == free_pages


def tree(root):
    """Every entry under root (hidden ones too): path -> 'dir' or the SHA-256 of its bytes."""
    out = {}
    for base, dirs, files in os.walk(root):
        for n in dirs:
            out[os.path.relpath(os.path.join(base, n), root)] = "dir"
        for n in files:
            p = os.path.join(base, n)
            out[os.path.relpath(p, root)] = hashlib.sha256(Path(p).read_bytes()).hexdigest()
    return out


def refused(argv, root, capfd, *words):
    """Run `rifi argv` in-process: exit 2, one line on stderr holding words, no traceback,
    and nothing under root changed."""
    before = tree(root)
    capfd.readouterr()
    rc = cli.main([str(a) for a in argv])
    err = capfd.readouterr().err.strip()
    assert rc == 2, (rc, err)
    assert "\n" not in err and "Traceback" not in err, err
    for w in words:
        assert str(w) in err, (w, err)
    assert tree(root) == before
    return err


# --------------------------------------------------------------------------- the commands
#: name -> (argv of a target, what the target is: a file suffix, or "/" and a file the
#: command writes in its folder)
COMMANDS = {
    "review --recover": (lambda t, g: ["review", g["mcap"], "--recover", t], ".mcap"),
    "review --plot": (lambda t, g: ["review", g["mcap"], "--plot", t], ".png"),
    "review --foxglove-layout": (lambda t, g: ["review", g["mcap"], "--foxglove-layout", t],
                                 ".json"),
    "export-ssp": (lambda t, g: ["export-ssp", SINGLE, "-o", t], ".ssp"),
    "review --csv": (lambda t, g: ["review", g["mcap"], "--csv", t], "/arm1_wrench.csv"),
    "urdf": (lambda t, g: ["urdf", "-o", t], "/arm2.urdf"),
    "sweep": (lambda t, g: ["sweep", g["sweep"], "-o", t, "--jobs", "1", "--quiet"],
              "/sweep.csv"),
    "reproduce": (lambda t, g: ["reproduce", "-o", t, "--quick", "--jobs", "1", "--quiet"],
                  "/report.md"),
    "build": (lambda t, g: ["build", "--dest", t], "/ArmController.fmu"),
    "explain-bounds": (lambda t, g: ["explain-bounds", "-o", t, "--k", "1e5,1e6,2",
                                     "--zeta", "0.2,0.8,2", "--no-refine"],
                       "/explain_bounds.json"),
}
FILES = [c for c, (_, what) in COMMANDS.items() if not what.startswith("/")]
FOLDERS = [c for c in COMMANDS if c not in FILES]


def target(command, where):
    what = COMMANDS[command][1]
    return where / ("out" + what if what.startswith(".") else "out")


def argv(command, t, good):
    return COMMANDS[command][0](t, good)


@pytest.mark.parametrize("command", FILES)
def test_a_file_target_that_is_a_folder(command, tmp_path, good, capfd):
    t = target(command, tmp_path)
    t.mkdir()
    (t / "inside").write_bytes(FOREIGN)
    refused(argv(command, t, good), tmp_path, capfd, t, "it is a folder")


@pytest.mark.parametrize("command", FOLDERS)
def test_a_folder_target_that_is_a_file(command, tmp_path, good, capfd):
    t = target(command, tmp_path)
    t.write_bytes(FOREIGN)
    refused(argv(command, t, good), tmp_path, capfd, t, "not a directory")


@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_file_that_is_not_ours_is_kept(command, tmp_path, good, capfd):
    t = target(command, tmp_path)
    what = COMMANDS[command][1]
    foreign = t if not what.startswith("/") else t / what[1:]
    foreign.parent.mkdir(exist_ok=True)
    foreign.write_bytes(FOREIGN)
    refused(argv(command, t, good), tmp_path, capfd, foreign, "it exists and is not",
            "not overwritten")
    assert foreign.read_bytes() == FOREIGN


@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_read_only_folder(command, readonly, tmp_path, good, capfd):
    t = target(command, readonly)
    err = refused(argv(command, t, good), tmp_path, capfd, t, readonly)
    assert "read-only file system" in err or "permission denied" in err


@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_parent_that_is_a_file(command, tmp_path, good, capfd):
    (tmp_path / "FILE").write_bytes(FOREIGN)
    t = target(command, tmp_path / "FILE" / "sub")
    refused(argv(command, t, good), tmp_path, capfd, t, tmp_path / "FILE", "is a file")


#: what a previous run of the command left at its target (a file of its own kind), so that
#: the full-disk case shows the previous file is kept
PREVIOUS = {
    "review --recover": lambda t, g: t.write_bytes(g["mcap"].read_bytes()),
    "review --plot": lambda t, g: t.write_bytes(O.PNG_MAGIC + b"an older plot"),
    "review --foxglove-layout": lambda t, g: t.write_text('{"configById": {}}'),
    "review --csv": lambda t, g: (t.mkdir(), (t / "arm1_wrench.csv").write_text("time,x\n0,1\n")),
    "urdf": lambda t, g: (t.mkdir(), (t / "arm1.urdf").write_text('<robot name="arm1"/>\n')),
    "sweep": lambda t, g: t.mkdir(),
    "reproduce": lambda t, g: t.mkdir(),
    "build": lambda t, g: (t.mkdir(), (t / ".build.lock").touch(), (t / ".native").mkdir()),
    "explain-bounds": lambda t, g: (t.mkdir(), (t / "explain_bounds.json").write_text(
        '{"targets": {}, "model": "an older record"}')),
}
@pytest.mark.parametrize("command", list(COMMANDS))     # each under 2 s: none marked slow
def test_a_disk_that_fills_while_writing(command, disk, good, capfd):
    """One page is free: the check passes, the write meets ENOSPC; the previous file stays."""
    t = target(command, disk)
    if command in PREVIOUS:
        PREVIOUS[command](t, good)
    fill(disk, free_pages=1)
    refused(argv(command, t, good), disk, capfd, "no space left on the device of", t)


def test_a_full_disk_is_found_before_the_work(disk, good, capfd):
    fill(disk, free_pages=0)
    t = disk / "out"
    refused(["urdf", "-o", t], disk, capfd, f"no space left on the device of {t}")


def test_the_issues_recover_onto_a_toml(tmp_path, good):
    """`rifi review good.mcap --recover notes.toml` replaced the TOML with an MCAP (exit 0);
    the console command now refuses it, the TOML kept."""
    notes = tmp_path / "notes.toml"
    notes.write_text('title = "my notes"\n')
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "review", str(good["mcap"]),
                        "--recover", str(notes)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and str(notes) in p.stderr
    assert "Traceback" not in p.stderr and notes.read_text() == 'title = "my notes"\n'
    assert sorted(os.listdir(tmp_path)) == ["notes.toml"]


# --------------------------------------------------------------------------- the rule itself
def _zip(path, member):
    with zipfile.ZipFile(path, "w") as z:
        z.writestr(member, "<x/>")


OURS = {     # kind -> a file of that kind as rifi writes it
    "MCAP": lambda p: p.write_bytes(O.MCAP_MAGIC + b"..."),
    "PNG": lambda p: p.write_bytes(O.PNG_MAGIC + b"..."),
    "SSP": lambda p: _zip(p, "SystemStructure.ssd"),
    "FMU": lambda p: _zip(p, "modelDescription.xml"),
    "PARQUET": lambda p: p.write_bytes(b"PAR1 cut short"),
    "SWEEP_CSV": lambda p: p.write_text('"point","arm1.kappa"\n0,0.9\n'),
    "REVIEW_CSV": lambda p: p.write_text("time,measured[1]\n0.0,1.0\n"),
    "URDF": lambda p: p.write_text('<?xml version="1.0"?>\n<robot name="arm1"/>\n'),
    "REPORT_MD": lambda p: p.write_text("# Reproduction of section V: ...\n"),
    "OSP_SCENARIO": lambda p: p.write_text(json.dumps({"events": [], "end": 1.0})),
    "FOXGLOVE_LAYOUT": lambda p: p.write_text(json.dumps({"configById": {}})),
    "SWEEP_JSON": lambda p: p.write_text(json.dumps({"sweep": "s.toml", "executor": {}})),
    "RESULTS_JSON": lambda p: p.write_text(json.dumps({"runs": [], "bounds": []})),
    "EXPLAIN_JSON": lambda p: p.write_text(json.dumps({"targets": {}, "model": "m"})),
    "MANIFEST": lambda p: p.write_text(json.dumps({"ArmController": {"hash": "ab"}})),
}


@pytest.mark.parametrize("name", sorted(OURS))
def test_each_kind_replaces_its_own_and_nothing_else(name, tmp_path):
    kind = getattr(O, name)
    own = tmp_path / f"own{kind.suffixes[0]}"
    OURS[name](own)
    assert O.check_file(own, kind) == own
    O.write_bytes(own, kind, b"new")                       # replaced, atomically
    assert own.read_bytes() == b"new" and os.listdir(tmp_path) == [own.name]
    other = tmp_path / f"other{kind.suffixes[0]}"
    other.write_bytes(FOREIGN)
    with pytest.raises(OutputError, match="not overwritten"):
        O.write_bytes(other, kind, b"new")
    assert other.read_bytes() == FOREIGN
    (tmp_path / f"empty{kind.suffixes[0]}").touch()       # nothing to lose: replaced
    O.write_bytes(tmp_path / f"empty{kind.suffixes[0]}", kind, b"new")
    with pytest.raises(OutputError, match="ending in"):
        O.check_file(tmp_path / "x.toml", kind)


def test_a_failed_writer_leaves_nothing(tmp_path):
    """The temporary file and the folders made for it go; the previous file stays."""
    (tmp_path / "keep.png").write_bytes(O.PNG_MAGIC + b"old")
    with pytest.raises(RuntimeError):
        with O.atomic(tmp_path / "keep.png", O.PNG) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("the writer failed")
    with pytest.raises(RuntimeError):
        with O.atomic(tmp_path / "a" / "b" / "new.png", O.PNG) as tmp:
            raise RuntimeError("the writer failed")
    assert os.listdir(tmp_path) == ["keep.png"]
    assert (tmp_path / "keep.png").read_bytes() == O.PNG_MAGIC + b"old"


def test_a_stage_with_one_file_not_ours_moves_none(tmp_path):
    d = tmp_path / "csv"
    d.mkdir()
    (d / "b.csv").write_bytes(FOREIGN)
    with pytest.raises(OutputError, match="b.csv"):
        with O.staged(d, lambda n: O.REVIEW_CSV) as stage:
            (stage / "a.csv").write_text("time,x\n")
            (stage / "b.csv").write_text("time,x\n")
    assert sorted(os.listdir(d)) == ["b.csv"] and (d / "b.csv").read_bytes() == FOREIGN


def test_an_enospc_is_a_disk_full_error(tmp_path):
    """/dev/full as the writer's file: the error names the target as a full disk."""
    with pytest.raises(DiskFullError, match=f"no space left on the device of {tmp_path / 'x.png'}"):
        with O.atomic(tmp_path / "x.png", O.PNG):
            with open("/dev/full", "wb") as f:
                f.write(b"x")
                f.flush()
    assert os.listdir(tmp_path) == []
