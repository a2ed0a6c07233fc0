"""The output-folder guard (``auvnav.outputs``): never the user's files, never an input, atomic replacement."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from auvnav import outputs
from auvnav.errors import AuvnavError, DataError, OutputError
from auvnav.outputs import (
    MARKER,
    UnsafeOutputError,
    check_output_dir,
    check_output_file,
    clean_stale,
    output_dir,
    read_marker,
)


def _make_output(path: Path, kind: str = "run", content: str = "old") -> Path:
    with output_dir(path, kind=kind, command=f"auvnav {kind}") as tmp:
        (tmp / "data.txt").write_text(content)
    return path


def _hidden(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


def test_a_new_folder_gets_a_complete_marker(tmp_path):
    out = _make_output(tmp_path / "r")
    m = read_marker(out)
    assert m is not None and m.kind == "run" and m.command == "auvnav run" and m.complete
    from auvnav import __version__

    assert m.version == __version__
    assert json.loads((out / MARKER).read_text())["auvnav_output"] == 1
    assert (out / "data.txt").read_text() == "old"
    assert _hidden(tmp_path) == []
    assert oct(out.stat().st_mode & 0o777) == oct(0o777 & ~_umask())


def _umask() -> int:
    m = os.umask(0o022)
    os.umask(m)
    return m


# Each case builds a situation in tmp_path and returns (out, inputs, overwrite, kind, expected message part).
def _user_folder(tmp):
    (tmp / "precious").mkdir()
    (tmp / "precious" / "thesis.tex").write_text("years of work")
    return tmp / "precious", (), True, "run", "auvnav did not write"


def _out_is_input(tmp):
    _make_output(tmp / "b", "bundle")
    return tmp / "b", (tmp / "b",), True, "bundle", "is the input"


def _out_inside_input(tmp):
    (tmp / "src").mkdir()
    return tmp / "src" / "bundle", (tmp / "src",), False, "bundle", "is inside the input"


def _out_contains_input(tmp):
    (tmp / "data").mkdir()
    (tmp / "data" / "log.bag").write_bytes(b"x")
    return tmp / "data", (tmp / "data" / "log.bag",), True, "bundle", "contains the input"


def _input_via_symlink(tmp):
    (tmp / "real").mkdir()
    (tmp / "link").symlink_to(tmp / "real")
    return tmp / "real" / "out", (tmp / "link",), False, "run", "is inside the input"


def _out_is_a_symlink(tmp):
    _make_output(tmp / "r")
    (tmp / "l").symlink_to(tmp / "r")
    return tmp / "l", (), True, "run", "symbolic link"


def _out_is_a_file(tmp):
    (tmp / "f.txt").write_text("x")
    return tmp / "f.txt", (), True, "run", "exists and is not a folder"


def _out_under_a_file(tmp):
    (tmp / "f.txt").write_text("x")
    return tmp / "f.txt" / "sub", (), True, "run", "f.txt is not a folder"


def _other_kind(tmp):
    _make_output(tmp / "b", "bundle")
    return tmp / "b", (), True, "run", "holds an auvnav bundle output, not a run output"


def _other_kind_with_a_vowel(tmp):
    _make_output(tmp / "b", "bundle")
    return tmp / "b", (), True, "eval", "holds an auvnav bundle output, not an eval output"


def _same_kind_without_overwrite(tmp):
    _make_output(tmp / "r", "run")
    return tmp / "r", (), False, "run", "pass --overwrite"


def _forged_marker(tmp):
    (tmp / "x").mkdir()
    (tmp / "x" / MARKER).write_text("not json")
    return tmp / "x", (), True, "run", "not an auvnav output marker"


def _marker_is_a_fifo(tmp):
    (tmp / "x").mkdir()
    os.mkfifo(tmp / "x" / MARKER)
    return tmp / "x", (), True, "run", "not an auvnav output marker"


CASES = [
    _user_folder,
    _out_is_input,
    _out_inside_input,
    _out_contains_input,
    _input_via_symlink,
    _out_is_a_symlink,
    _out_is_a_file,
    _out_under_a_file,
    _other_kind,
    _other_kind_with_a_vowel,
    _same_kind_without_overwrite,
    _forged_marker,
    _marker_is_a_fifo,
]


@pytest.mark.parametrize("case", CASES, ids=[c.__name__.lstrip("_") for c in CASES])
def test_refused_before_anything_is_written(tmp_path, case):
    out, inputs, overwrite, kind, expected = case(tmp_path)
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    with pytest.raises(UnsafeOutputError, match=expected) as err:
        with output_dir(out, kind=kind, inputs=inputs, overwrite=overwrite) as tmp:
            (tmp / "new.txt").write_text("must not appear")
    assert isinstance(err.value, OutputError) and isinstance(err.value, AuvnavError)
    assert "\n" not in str(err.value) and str(out) in str(err.value)
    assert sorted(str(p) for p in tmp_path.rglob("*")) == before


@pytest.mark.parametrize("spelling", [".", "./", "", "sub/.."])
def test_the_current_directory_is_refused(tmp_path, monkeypatch, spelling):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sub").mkdir()
    with pytest.raises(UnsafeOutputError, match="current directory|empty path"):
        check_output_dir(Path(spelling) if spelling else "", kind="run")
    with pytest.raises(UnsafeOutputError, match="contains the current directory"):
        monkeypatch.chdir(tmp_path / "sub")
        check_output_dir("..", kind="run")


def test_empty_folder_is_taken_over_and_overwrite_replaces_same_kind(tmp_path):
    (tmp_path / "e").mkdir()
    _make_output(tmp_path / "e", content="first")
    with output_dir(tmp_path / "e", kind="run", overwrite=True) as tmp:
        (tmp / "other.txt").write_text("second")
    assert sorted(p.name for p in (tmp_path / "e").iterdir()) == [MARKER, "other.txt"]
    assert _hidden(tmp_path) == []


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two-renames"])
@pytest.mark.parametrize("failure", [DataError("bad line (planted)"), KeyboardInterrupt()], ids=["error", "ctrl-c"])
def test_overwrite_keeps_the_old_output_when_the_new_one_fails(tmp_path, monkeypatch, exchange, failure):
    if not exchange:
        monkeypatch.setattr(outputs, "_exchange", lambda a, b: False)
    out = _make_output(tmp_path / "r", content="old")
    with pytest.raises(type(failure)):
        with output_dir(out, kind="run", overwrite=True) as tmp:
            (tmp / "data.txt").write_text("half")
            raise failure
    assert (out / "data.txt").read_text() == "old" and _hidden(tmp_path) == []
    with output_dir(out, kind="run", overwrite=True) as tmp:
        (tmp / "data.txt").write_text("new")
    assert (out / "data.txt").read_text() == "new" and _hidden(tmp_path) == []


def test_something_appearing_during_the_run_is_not_replaced(tmp_path):
    out = tmp_path / "r"
    with pytest.raises(UnsafeOutputError, match="auvnav did not write"):
        with output_dir(out, kind="run") as tmp:
            (tmp / "data.txt").write_text("new")
            out.mkdir()
            (out / "user.txt").write_text("mine")
    assert sorted(p.name for p in out.iterdir()) == ["user.txt"] and _hidden(tmp_path) == []


SLEEPER = """
import sys, time
from auvnav.outputs import output_dir
with output_dir(sys.argv[1], kind="run", overwrite=True) as tmp:
    (tmp / "data.txt").write_text("partial")
    print(tmp, flush=True)
    time.sleep(60)
"""


@pytest.mark.parametrize("previous", [False, True], ids=["fresh", "over-an-old-run"])
def test_sigkill_mid_run_then_rerun_cleans_up(tmp_path, previous):
    out = tmp_path / "r"
    if previous:
        _make_output(out, content="old")
    p = subprocess.Popen([sys.executable, "-c", SLEEPER, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        tmp = Path(p.stdout.readline().strip())
        assert tmp.is_dir() and tmp.parent == tmp_path
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait(30)
    assert _hidden(tmp_path) == [tmp.name]  # the killed run's temporary folder is left behind ...
    assert (out / "data.txt").read_text() == "old" if previous else not out.exists()
    with output_dir(out, kind="run", overwrite=True) as new:
        (new / "data.txt").write_text("rerun")
    assert _hidden(tmp_path) == []  # ... and removed by the next run
    assert (out / "data.txt").read_text() == "rerun"


def test_a_killed_swap_puts_the_old_output_back(tmp_path):
    out = _make_output(tmp_path / "r", content="old")
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    aside = tmp_path / f".r.auvnav-old.{pid}.abc123"
    os.replace(out, aside)  # what a kill between the two renames of the fallback swap leaves
    assert clean_stale(out) == [] and (out / "data.txt").read_text() == "old"
    assert _hidden(tmp_path) == []


def test_clean_stale_touches_only_dead_auvnav_temporaries(tmp_path):
    out = tmp_path / "r"
    alive = tmp_path / f".r.auvnav-tmp.{os.getppid()}.aaaa"  # a live process (pytest's parent)
    alive.mkdir()
    (alive / MARKER).write_text("{}")
    lookalike = tmp_path / ".r.auvnav-tmp.999999999.bbbb"  # dead pid but no marker: not ours
    lookalike.mkdir()
    (lookalike / "user.txt").write_text("x")
    ours = tmp_path / ".r.auvnav-tmp.999999999.cccc"
    ours.mkdir()
    (ours / MARKER).write_text("{}")
    other_name = tmp_path / ".q.auvnav-tmp.999999999.dddd"
    other_name.mkdir()
    (other_name / MARKER).write_text("{}")
    assert clean_stale(out) == [ours]
    assert alive.is_dir() and lookalike.is_dir() and other_name.is_dir() and not ours.exists()


FILE_CASES = {
    "existing-without-overwrite": (lambda t: (t / "a.html").write_text("x") and t / "a.html", "already exists"),
    "a-folder": (lambda t: (t / "d").mkdir() or t / "d", "is a folder"),
    "a-fifo": (lambda t: os.mkfifo(t / "p") or t / "p", "special file"),
    "an-input": (lambda t: (t / "in.toml").write_text("x") and t / "in.toml", "is the input"),
}


@pytest.mark.parametrize("name", list(FILE_CASES))
def test_single_output_files(tmp_path, name):
    make, expected = FILE_CASES[name]
    path = make(tmp_path)
    inputs = (path,) if name == "an-input" else ()
    with pytest.raises(UnsafeOutputError, match=expected):
        check_output_file(path, inputs=inputs, overwrite=name == "an-input")
    check_output_file(tmp_path / "new.html")
    (tmp_path / "new.html").write_text("x")
    check_output_file(tmp_path / "new.html", overwrite=True)


def test_overwrite_replaces_only_a_file_of_the_kind_written(tmp_path):
    data = tmp_path / "imu.csv"  # e.g. `auvnav report RUN --out BUNDLE/imu.csv --overwrite`
    data.write_text("t_s\n")
    with pytest.raises(UnsafeOutputError, match=r"imu.csv: already exists and is not an HTML file .*\.html or \.htm"):
        check_output_file(data, overwrite=True, what="HTML file", suffixes=(".html", ".htm"))
    assert data.read_text() == "t_s\n"
    (tmp_path / "old.HTML").write_text("x")
    check_output_file(tmp_path / "old.HTML", overwrite=True, what="HTML file", suffixes=(".html", ".htm"))


def test_overwrite_is_offered_only_where_it_would_replace_the_file(tmp_path):
    """``report --out notes.txt`` said "pass --overwrite to replace it", and with --overwrite refused the file (not
    an HTML file); a user's own HTML page likewise (no report signature). The refusal without --overwrite now
    gives the reason that holds with it too; an earlier report is still offered --overwrite."""
    kw = {"what": "HTML file", "suffixes": (".html", ".htm"), "signature": b"<title>auvnav"}
    (tmp_path / "notes.txt").write_text("my notes")
    (tmp_path / "mine.html").write_text("<html><title>my dive</title></html>")
    (tmp_path / "old.html").write_text("<html><title>auvnav report</title></html>")
    for name, why in (("notes.txt", "is not an HTML file (expected"), ("mine.html", "is not an HTML file auvnav")):
        with pytest.raises(UnsafeOutputError, match="already exists") as exc:
            check_output_file(tmp_path / name, **kw)
        assert why in str(exc.value) and "--overwrite" not in str(exc.value)
    with pytest.raises(UnsafeOutputError, match="already exists; pass --overwrite to replace it$"):
        check_output_file(tmp_path / "old.html", **kw)
    check_output_file(tmp_path / "old.html", overwrite=True, **kw)


CLI = "import sys; from auvnav.cli import main; sys.exit(main(sys.argv[1:]))"


def _cli(*args: str, cwd: Path | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    env = dict(os.environ, COLUMNS="160", MPLBACKEND="Agg")
    return subprocess.run(
        [sys.executable, "-c", CLI, *args], capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env
    )


SIM = ("simulate", "--duration", "2", "--no-camera", "--no-sonar", "-q")


def test_cli_guard_on_simulate_and_run(tmp_path, example_bundle, monkeypatch, capsys):
    """The guard as users meet it (in-process ``main``: the subprocess form is the walk test's): one line, exit 2."""
    from auvnav.cli import main

    def err(*args: str) -> tuple[int, str]:
        code = main(list(args))
        return code, capsys.readouterr().err

    (tmp_path / "precious").mkdir()
    (tmp_path / "precious" / "thesis.tex").write_text("years of work")
    code, e = err("run", str(example_bundle), "--out", str(tmp_path / "precious"))
    assert code == 2 and e.count("\n") == 1 and "auvnav did not write" in e
    assert (tmp_path / "precious" / "thesis.tex").read_text() == "years of work"
    code, e = err("run", str(example_bundle), "--out", str(example_bundle))
    assert code == 2 and "is the input" in e and e.count("\n") == 1
    monkeypatch.chdir(tmp_path)
    code, e = err("run", str(example_bundle), "--out", ".")
    assert code == 2 and "current directory" in e and e.count("\n") == 1
    b = tmp_path / "b"
    assert err(*SIM, "--out", str(b))[0] == 0
    assert read_marker(b).kind == "bundle" and read_marker(b).command == "auvnav simulate"
    code, e = err(*SIM, "--out", str(b))
    assert code == 2 and "pass --overwrite" in e
    assert err(*SIM, "--out", str(b), "--overwrite")[0] == 0
    code, e = err("run", str(b), "--out", str(b / "run"))
    assert code == 2 and "is inside the input" in e
    code, e = err("import", "stpere", str(tmp_path / "precious"), "--out", str(tmp_path / "precious" / "b"))
    assert code == 2 and "is inside the input" in e
    code, e = err("config", "dump", "--out", str(tmp_path / "precious" / "thesis.tex"))
    assert code == 2 and "already exists and is not" in e and "--overwrite" not in e  # it would not replace it
    assert (tmp_path / "precious" / "thesis.tex").read_text() == "years of work"
    assert _hidden(tmp_path) == []


@pytest.mark.slow
def test_cli_simulate_killed_then_rerun(tmp_path):
    """``auvnav simulate`` SIGKILLed while writing, then run again (~20 s loaded: two interpreter start-ups)."""
    out = tmp_path / "b"
    env = dict(os.environ, MPLBACKEND="Agg")
    p = subprocess.Popen(
        [sys.executable, "-c", CLI, "simulate", "--duration", "3000", "--no-camera", "-q", "--out", str(out)],
        env=env,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        while not _hidden(tmp_path) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _hidden(tmp_path), "the temporary folder never appeared"
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait(30)
    assert len(_hidden(tmp_path)) == 1 and not out.exists()
    r = _cli(*SIM, "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert _hidden(tmp_path) == [] and read_marker(out).complete
