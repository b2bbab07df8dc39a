"""Bad level and study files: one line, exit status 2, within seconds, never a traceback.

The corpus is kept as files: ``tests/data/bad_levels/*.toml`` and
``tests/data/bad_studies/*.toml``, each starting with ``# expect: FRAGMENT``, the part of
the one-line message that says what is wrong. Paths that cannot live in a repository
(a FIFO, a symlink to ``/dev/zero``, a directory, a path longer than the system
allows) are made in a temporary folder.
"""

from __future__ import annotations

import contextlib
import io
import os
import time
import tomllib
from pathlib import Path

import pytest
from soclab.cli.main import main

from tests.cliout import problem_text

DATA = Path(__file__).resolve().parent / "data"
BAD_LEVELS = sorted((DATA / "bad_levels").glob("*.toml"))
BAD_STUDIES = sorted((DATA / "bad_studies").glob("*.toml"))


def expected(path: Path) -> str:
    first = path.read_text(encoding="utf-8").splitlines()[0]
    assert first.startswith("# expect: "), f"{path.name}: first line must be '# expect: ...'"
    return first.removeprefix("# expect: ")


def run(argv: list[str]) -> tuple[int, str, float]:
    """Exit status, one-line problem text and the CPU seconds the command took (CPU,
    not wall time: a loaded machine must not fail a check on how much work a refusal is)."""
    out, err = io.StringIO(), io.StringIO()
    t0 = time.process_time()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, problem_text(err.getvalue()), time.process_time() - t0


def assert_refused(argv: list[str], fragment: str) -> str:
    code, err, seconds = run(argv)
    lines = err.strip().splitlines()
    assert code == 2, (argv[-1], err)
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("soclab: error: "), lines
    assert fragment in lines[0], (fragment, lines[0])
    assert seconds < 10, f"{argv}: took {seconds:.1f} s of CPU to refuse"
    return lines[0]


def study_argv(path: Path | str, db: Path) -> list[str]:
    return ["--db", str(db), "simulate", "--study", str(path), "--k", "0.5", "--threshold", "0.5"]


def test_the_corpus_is_there():
    assert len(BAD_LEVELS) >= 15 and len(BAD_STUDIES) >= 12


@pytest.mark.parametrize("path", BAD_LEVELS, ids=[p.stem for p in BAD_LEVELS])
def test_bad_level_is_refused_in_one_line(path: Path):
    line = assert_refused(["levels", "check", str(path)], expected(path))
    assert str(path) in line


@pytest.mark.parametrize("path", BAD_STUDIES, ids=[p.stem for p in BAD_STUDIES])
def test_bad_study_is_refused_in_one_line(path: Path, tmp_path: Path):
    line = assert_refused(study_argv(path, tmp_path / "s.sqlite"), expected(path))
    assert str(path) in line
    assert not (tmp_path / "s.sqlite").exists()  # refused before any database was made


def special_paths(tmp: Path) -> dict[str, tuple[Path, str]]:
    """Paths that are no regular file, with the fragment each message must hold."""
    fifo = tmp / "fifo.toml"
    os.mkfifo(fifo)
    zero = tmp / "zero.toml"
    zero.symlink_to("/dev/zero")
    folder = tmp / "folder.toml"
    folder.mkdir()
    long = tmp / ("x" * 5000 + ".toml")
    return {
        "fifo": (fifo, "a FIFO (named pipe), not a regular file"),
        "dev_zero": (zero, "a device, not a regular file"),
        "directory": (folder, "a directory, not a regular file"),
        "long_path": (long, "File name too long"),
    }


@pytest.mark.parametrize("kind", ["fifo", "dev_zero", "directory", "long_path"])
def test_level_path_that_is_no_regular_file(kind: str, tmp_path: Path):
    path, fragment = special_paths(tmp_path)[kind]
    assert_refused(["levels", "check", str(path)], fragment)


@pytest.mark.parametrize("kind", ["fifo", "dev_zero", "directory", "long_path"])
def test_study_path_that_is_no_regular_file(kind: str, tmp_path: Path):
    path, fragment = special_paths(tmp_path)[kind]
    assert_refused(study_argv(path, tmp_path / "s.sqlite"), fragment)


@pytest.mark.parametrize("kind", ["fifo", "dev_zero"])
def test_study_level_path_that_is_no_regular_file(kind: str, tmp_path: Path):
    path, fragment = special_paths(tmp_path)[kind]
    study = tmp_path / "study.toml"
    study.write_text(f'[study]\nid = "s"\n[[blocks]]\nname = "b"\nlevels = ["{path.name}"]\n')
    line = assert_refused(study_argv(study, tmp_path / "s.sqlite"), fragment)
    assert "blocks[0].levels[0]" in line


def test_oversized_level_file(tmp_path: Path):
    from soclab.common.safeload import MAX_INPUT_BYTES

    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:
        fh.truncate(MAX_INPUT_BYTES + 1)
    assert_refused(["levels", "check", str(big)], "larger than the 8 MB")


def test_hundred_thousand_obstacles_are_refused_quickly(tmp_path: Path):
    """A generated level far beyond the cap (the corpus keeps one just past it)."""
    rows = "".join(f"[[obstacles]]\nx = 270\ny = {100 + i // 50}\nr = 5\n" for i in range(100_000))
    path = tmp_path / "many.toml"
    path.write_text(
        '[level]\nid = "t"\nlength = 2000\n[walls]\nleft = [[250, 0], [250, 2000]]\n'
        "right = [[550, 0], [550, 2000]]\n" + rows
    )
    assert_refused(["levels", "check", str(path)], "expected at most 2000 entries")


BAD_RESCUE = DATA / "bad_rescue"
RESCUE_EXPECTED = tomllib.loads((BAD_RESCUE / "expected.toml").read_text())


@pytest.mark.parametrize("name", sorted(RESCUE_EXPECTED))
def test_bad_rescue_file_is_refused_in_one_line(name: str, tmp_path: Path):
    db = f"sqlite:///{tmp_path / 'r.sqlite'}"
    assert_refused(["--db", db, "db", "rescue", str(BAD_RESCUE / name)], RESCUE_EXPECTED[name])


def test_every_bad_rescue_file_has_an_expectation():
    assert {p.name for p in BAD_RESCUE.glob("*.json")} == set(RESCUE_EXPECTED)


@pytest.mark.parametrize("kind", ["fifo", "dev_zero", "directory", "long_path"])
def test_rescue_path_that_is_no_regular_file(kind: str, tmp_path: Path):
    path, fragment = special_paths(tmp_path)[kind]
    assert_refused(
        ["--db", f"sqlite:///{tmp_path / 'r.sqlite'}", "db", "rescue", str(path)], fragment
    )
