"""Outputs: every output path is checked before any work, written whole or
not at all, with the permissions the user's umask gives (moldosc.io)."""

import errno
import os
import stat
from pathlib import Path

import pytest

from moldosc.cli import main
from moldosc.cli.simulate import write_results
from moldosc.errors import OutputError
from moldosc.io import atomic_paths, write_text

#: A command with each of its outputs, fast enough to reach the writing step.
QUICK = ["simulate", "nucor-testbed", "--duration", "2.5", "--n", "20", "--no-match-resonance"]

#: (command before the output flag, flag, what a good value looks like).
OUTPUTS = [
    (["freqresp", "nucor-testbed", "--points", "50"], "--plot", "fr.png"),
    (["freqresp", "nucor-testbed", "--points", "50"], "--csv", "fr.csv"),
    (["modes", "nucor-testbed", "--n", "8"], "--csv", "m.csv"),
    (["discretization", "nucor-testbed", "--n", "20"], "--plot", "d.png"),
    (["discretization", "nucor-testbed", "--n", "20"], "--csv", "d.csv"),
    (QUICK, "--out", "run.h5"),
    (QUICK, "--csv", "run.csv"),
    (QUICK, "--write-spec", "run.json"),
    (["fmu", "export", "nucor-testbed"], "--out", "t.fmu"),
    (["serve", "nucor-testbed", "--controller", "p", "--duration", "0.2"], "--record", "r.h5"),
]


def _bad_paths(tmp_path, good):
    """Paths that cannot become a result file, with what the message must say."""
    suffix = os.path.splitext(good)[1]
    folder = tmp_path / f"a-folder{suffix}"
    folder.mkdir()
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    target = tmp_path / "target"
    target.write_text("keep me")
    link = tmp_path / f"link{os.path.splitext(good)[1]}"
    link.symlink_to(target)
    fifo = tmp_path / f"fifo{os.path.splitext(good)[1]}"
    os.mkfifo(fifo)
    long_name = "x" * 260 + os.path.splitext(good)[1]
    return [
        ("", "give a file name"),
        (str(folder), "is a directory"),
        (str(a_file / good), "is a file, not a directory"),
        (str(link), "symbolic link"),
        (str(fifo), "special file"),
        (str(tmp_path / long_name), "this file system allows"),
    ]


@pytest.mark.parametrize("argv, flag, good", OUTPUTS, ids=[f"{a[0]} {f}" for a, f, _ in OUTPUTS])
def test_unusable_output_paths_are_refused_before_any_work(tmp_path, capsys, argv, flag, good):
    for path, message in _bad_paths(tmp_path, good):
        before = sorted(p.name for p in tmp_path.iterdir())
        assert main([*argv, flag, path]) == 2, path
        err = capsys.readouterr().err
        assert message in err and flag in err and err.count("\n") == 1 and "Traceback" not in err, (path, err)
        assert sorted(p.name for p in tmp_path.iterdir()) == before, "nothing made, nothing replaced"
    assert (tmp_path / "target").read_text() == "keep me"
    assert stat.S_ISFIFO(os.stat(tmp_path / f"fifo{os.path.splitext(good)[1]}").st_mode)


@pytest.mark.parametrize("argv, flag, name", [
    (["freqresp", "nucor-testbed"], "--plot", "frplot"),
    (["freqresp", "nucor-testbed"], "--plot", "fr.bmpx"),
    (QUICK, "--out", "run.csv"),
    (["modes", "nucor-testbed"], "--csv", "m.txt"),
    (["fmu", "export", "nucor-testbed"], "--out", "t.zip"),
])
def test_an_output_with_the_wrong_extension_is_refused(tmp_path, capsys, argv, flag, name):
    assert main([*argv, flag, str(tmp_path / name)]) == 2
    assert "file name ends in" in capsys.readouterr().err
    assert not list(tmp_path.iterdir()), "no empty file, no hidden temporary"


@pytest.mark.parametrize("argv", [["reproduce", "nucor-testbed"], ["diagnose", "recording.csv"]])
def test_a_folder_output_that_is_a_file_is_refused(tmp_path, capsys, argv):
    existing = tmp_path / "report"
    existing.write_text("x")
    assert main([*argv, "--out", str(existing)]) == 2
    assert "is not a directory" in capsys.readouterr().err


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_outputs_follow_the_umask(tmp_path, capsys, umask, mode):
    old = os.umask(umask)
    try:
        assert main([*QUICK, "--out", str(tmp_path / "run.h5"), "--csv", str(tmp_path / "run.csv")]) == 0
        write_text(tmp_path / "note.txt", "x")
    finally:
        os.umask(old)
    capsys.readouterr()
    for name in ("run.h5", "run.csv", "note.txt"):
        assert stat.S_IMODE(os.stat(tmp_path / name).st_mode) == mode, name


class _FailingSecond:
    """A result whose CSV writer meets a full disk after its HDF5 writer succeeded."""

    def to_hdf5(self, path, summary):
        path.write_text("hdf5")

    def to_csv(self, path):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))


def test_outputs_appear_together_or_not_at_all(tmp_path):
    h5, table = tmp_path / "run.h5", tmp_path / "run.csv"
    with pytest.raises(OutputError, match="cannot write .*run.csv: No space left on device"):
        write_results(_FailingSecond(), {}, str(h5), str(table))
    assert not list(tmp_path.iterdir()), "the first output went with the second; no temporaries left"
    with pytest.raises(OutputError):
        with atomic_paths([tmp_path / "a.txt"]) as (tmp,):
            tmp.write_text("half")
            raise OSError(errno.EIO, "I/O error")
    assert not list(tmp_path.iterdir())


def test_one_file_is_never_two_outputs_or_an_input_too(tmp_path, capsys):
    spec, h5 = tmp_path / "a.json", tmp_path / "a.h5"
    assert main([*QUICK, "--write-spec", str(spec)]) == 0
    cases = [
        ([*QUICK, "--out", str(h5), "--csv", str(tmp_path / "x" / ".." / "a.csv"), "--write-spec",
          str(tmp_path / "b.json")], "--write-spec writes the spec and stops"),
        (["simulate", "--spec", str(spec), "--write-spec", str(tmp_path / "x" / ".." / "a.json")],
         "is the input --spec"),
    ]
    for argv, message in cases:
        before = sorted(p.name for p in tmp_path.iterdir())
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
        assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert main(["simulate", "--spec", str(spec), "--out", str(h5)]) == 0
    capsys.readouterr()
    assert main(["simulate", "--spec", str(h5), "--out", str(h5)]) == 2
    assert "is the input --spec too" in capsys.readouterr().err


def test_a_full_disk_is_one_line_and_leaves_nothing(tmp_path, capsys, monkeypatch):
    def full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self))

    monkeypatch.setattr(type(tmp_path), "write_bytes", full)
    assert main([*QUICK, "--out", str(tmp_path / "run.h5"), "--csv", str(tmp_path / "run.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "No space left on device" in err and "run.h5" in err and ".run-" not in err
    assert not list(tmp_path.iterdir())


def test_a_folder_of_outputs_appears_whole_or_not_at_all(tmp_path):
    from moldosc.io import atomic_dir

    target = tmp_path / "report"
    with pytest.raises(OutputError, match=f"cannot write {target}/b.txt"):
        with atomic_dir(target) as work:
            write_text(work / "a.txt", "first")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(work / "b.txt"))
    assert not list(tmp_path.iterdir()), "no half folder, no temporary folder"
    target.mkdir()
    (target / "mine.txt").write_text("kept")
    with atomic_dir(target) as work:
        write_text(work / "a.txt", "new")
    assert sorted(p.name for p in target.iterdir()) == ["a.txt", "mine.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["report"]


@pytest.mark.parametrize("squatter", ["directory", "symlink", "fifo"])
def test_an_existing_folder_is_replaced_all_or_none(tmp_path, squatter):
    """A name in the folder that is not a regular file (a directory, a link, a FIFO) stops the move before
    any file moves: the folder is as it was, nothing temporary is left, the message names the entry."""
    from moldosc.io import atomic_dir

    target = tmp_path / "report"
    target.mkdir()
    (target / "a.txt").write_text("old a")
    elsewhere = tmp_path / "elsewhere.txt"
    elsewhere.write_text("not mine")
    {"directory": lambda p: p.mkdir(), "symlink": lambda p: p.symlink_to(elsewhere),
     "fifo": lambda p: os.mkfifo(p)}[squatter](target / "b.txt")
    before = sorted(p.name for p in target.iterdir())
    with pytest.raises(OutputError, match=f"cannot write {target}/b.txt: the folder holds a"):
        with atomic_dir(target) as work:
            for name in ("a.txt", "b.txt", "c.txt"):
                write_text(work / name, "new")
    assert sorted(p.name for p in target.iterdir()) == before
    assert (target / "a.txt").read_text() == "old a" and elsewhere.read_text() == "not mine"


@pytest.mark.parametrize("argv, name", [(["reproduce", "nucor-testbed"], "report.md"),
                                        (["diagnose", "RECORDING"], "diagnosis.json")])
def test_a_name_squatted_in_an_existing_folder_is_refused_before_the_work(tmp_path, capsys, monkeypatch, argv,
                                                                           name):
    """A directory named like one of the files a folder output writes is found before the work (a tester lost
    72 s of `reproduce` to a folder named report.md), not when the files move in."""
    import moldosc.reports

    out = tmp_path / "out"
    (out / name).mkdir(parents=True)
    recording = tmp_path / "r.csv"
    recording.write_text("time [s],piston [m],mold [m]\n0,0,0\n")
    monkeypatch.setattr(moldosc.reports, "case_report", lambda *a, **k: pytest.fail("the work started"))
    argv = [str(recording) if a == "RECORDING" else a for a in argv]
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"cannot write {out / name}: the folder holds a directory of that name" in err
    assert sorted(p.name for p in out.iterdir()) == [name]


@pytest.mark.parametrize("stuck", [False, True], ids=["put back", "kept aside"])
def test_a_failed_move_puts_the_replaced_files_back(tmp_path, monkeypatch, stuck):
    """A move that fails midway (an I/O error) undoes the moves before it; if the old files cannot even be put
    back, the folder holding them is kept and named: an old result is never lost."""
    from moldosc import io

    target = tmp_path / "report"
    target.mkdir()
    (target / "a.txt").write_text("old a")
    (target / "b.txt").write_text("old b")
    real_replace = os.replace

    def replace(src, dst):
        folder = Path(src).parent.name
        if Path(src).name == "b.txt" and Path(dst).parent == target and folder.startswith(".moldosc-") and (
                stuck or not folder.startswith(".moldosc-replaced-")):
            raise OSError(errno.EIO, os.strerror(errno.EIO), str(dst))
        real_replace(src, dst)

    monkeypatch.setattr(io.os, "replace", replace)
    with pytest.raises(OutputError, match="Input/output error") as failed:
        with io.atomic_dir(target) as work:
            write_text(work / "a.txt", "new a")
            write_text(work / "b.txt", "new b")
    if not stuck:
        assert {p.name: p.read_text() for p in target.iterdir()} == {"a.txt": "old a", "b.txt": "old b"}
        return
    (kept,) = target.glob(".moldosc-replaced-*")
    assert f"kept in {kept}" in str(failed.value)
    assert (target / "a.txt").read_text() == "old a" and (kept / "b.txt").read_text() == "old b"


def test_a_linked_folder_gets_the_files_where_it_points(tmp_path):
    """The temporary folder is made inside the link's target, so every move is a rename on that file system
    (was: beside the link, failing across devices after the work)."""
    from moldosc.io import atomic_dir

    real = tmp_path / "real"
    real.mkdir()
    link = tmp_path / "link"
    link.symlink_to(real)
    with atomic_dir(link) as work:
        assert work.parent == link
        write_text(work / "a.txt", "new")
    assert link.is_symlink() and (real / "a.txt").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]
    assert [p.name for p in real.iterdir()] == ["a.txt"]


def test_unreadable_inputs_and_long_folder_names_are_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe garbage")
    assert main(["show", "--config", str(bad)]) == 2
    assert "not UTF-8" in capsys.readouterr().err
    assert main(["reproduce", "nucor-testbed", "--out", str(tmp_path / ("c" * 260))]) == 2
    err = capsys.readouterr().err
    assert "File name too long" in err and err.count("\n") == 1


@pytest.mark.parametrize("argv", [["reproduce", "nucor-testbed", "--out", "OUT"], ["fmu", "export", "nucor-testbed",
                                                                                   "--out", "OUT/t.fmu"],
                                  ["freqresp", "nucor-testbed", "--plot", "OUT/f.png"]])
def test_an_output_the_disk_cannot_hold_is_refused_before_the_work(tmp_path, capsys, monkeypatch, argv):
    """`reproduce --out` on a full disk failed after 16 s of work; every output with a known size checks the
    free space first."""
    from moldosc import limits

    class Full:
        f_bavail, f_frsize = 10, 4096  # 41 kB

    monkeypatch.setattr(limits.os, "statvfs", lambda folder: Full())
    import moldosc.reports

    monkeypatch.setattr(moldosc.reports, "case_report", lambda *a, **k: pytest.fail("the work started"))
    argv = [a.replace("OUT", str(tmp_path / "out")) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "more than the 0.041 MB free" in err and err.count("\n") == 1, err
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("argv, name", [
    (["simulate", "nucor-testbed", "--n", "20", "--write-spec"], "run.json"),
    (["sweep", "nucor-testbed", "--grid", "beam.mold_mass=2100:2200:2", "--metric", "resonance", "--scheduler",
      "serial", "--out"], "table.parquet"),
    (["freqresp", "nucor-testbed", "--points", "50", "--csv"], "h.csv"),
    # Written through its own atomic writer inside the command's: the inner one replaces no user's file.
    (["simulate", "nucor-testbed", "--n", "20", "--duration", "3", "--out"], "run.h5"),
])
def test_an_output_that_replaces_a_file_says_so(tmp_path, capsys, argv, name):
    target = tmp_path / name
    target.write_text("a user's own file, not a moldosc output\n")  # not Parquet, not JSON: replaced, with a word
    assert main([*argv, str(target)]) == 0
    assert f"moldosc: replaced {target}\n" in capsys.readouterr().err
    assert target.read_bytes() != b"a user's own file, not a moldosc output\n"
    fresh = tmp_path / f"new-{name}"
    assert main([*argv, str(fresh)]) == 0
    assert "replaced" not in capsys.readouterr().err  # a new file is no replacement


def test_a_folder_output_names_the_files_it_replaced(tmp_path, capsys):
    out = tmp_path / "fr"
    assert main(["freqresp", "nucor-testbed", "--points", "50", "--plot", str(out / "h.png")]) == 0
    capsys.readouterr()
    from moldosc.io import atomic_dir

    (out / "keep.txt").write_text("kept\n")
    with atomic_dir(out) as work:
        (work / "h.png").write_bytes(b"x")
        (work / "new.txt").write_text("new\n")
    err = capsys.readouterr().err
    assert err == f"moldosc: replaced {out / 'h.png'}\n"
    assert (out / "keep.txt").read_text() == "kept\n"


def test_the_free_space_an_output_needs_is_within_1_5_of_what_it_writes(tmp_path, capsys, monkeypatch):
    """An FMU was refused at an estimated 4.19 MB where it needed 1.6 MB, a run's HDF5 at 8 bytes a value where
    gzip writes 5.3: an output that fits must not be refused by its estimate."""
    from moldosc import limits

    argv = {"fmu": ["fmu", "export", "nucor-testbed", "--out", str(tmp_path / "a.fmu")],
            "h5": ["simulate", "nucor-testbed", "--duration", "3", "--out", str(tmp_path / "a.h5")]}
    sizes = {}
    for name, command in argv.items():
        assert main(command) == 0
        sizes[name] = (tmp_path / f"a.{name}").stat().st_size
    capsys.readouterr()
    free = {"bytes": 0}

    class Room:
        f_frsize = 1

        @property
        def f_bavail(self):
            return free["bytes"]

    monkeypatch.setattr(limits.os, "statvfs", lambda folder: Room())
    for name, command in argv.items():
        command = [c.replace("a.", "b.") for c in command]
        free["bytes"] = int(1.5 * sizes[name])  # room for it, with half of it again
        assert main(command) == 0, name
        assert (tmp_path / f"b.{name}").stat().st_size == sizes[name]
        (tmp_path / f"b.{name}").unlink()
        free["bytes"] = sizes[name] - 1  # one byte short: refused, nothing written
        assert main(command) == 2, name
        assert "more than the" in capsys.readouterr().err
        assert not (tmp_path / f"b.{name}").exists()
