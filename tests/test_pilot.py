"""The README's pilot, end to end, with five bots instead of five people.

The same commands as the README's section "A pilot with five participants", on a
short variant of the fitting protocol (tests/studies/pilot_short.toml: two paper
levels cut short, twice each, in two blocks with breaks). Each step runs the
``soclab`` command from one project directory, so everything comes from one
database: the sessions listed, the fits in one table, a report of one participant
that holds only that participant's runs. The first steps run in fresh processes, as
typed at a terminal (one participant's terminal is a pipe whose reader has gone,
``| head``: its session still completes); the later ones run the same command line
in the test's process (tests/clirun.py), which finds the project file from the
working directory the same way and saves a fresh interpreter's start-up per step.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.clirun import soclab_here

REPO = Path(__file__).resolve().parents[1]
STUDY = REPO / "tests" / "studies" / "pilot_short.toml"
CODES = [f"B{i:02d}" for i in range(1, 6)]
#: A small fit (the README's uses the defaults): enough to give every code a row.
FIT_SMALL = ["--sim-reps", "2", "--starts", "1", "--popsize", "3", "--maxiter", "2"]


def database_of(res: subprocess.CompletedProcess) -> str:
    """The database a command says it uses (its first stderr line names it)."""
    lines = [x for x in res.stderr.splitlines() if x.startswith("soclab: database: ")]
    assert len(lines) == 1, res.stderr
    return lines[0].removeprefix("soclab: database: ").split(" (")[0]


def soclab_in(cwd: Path, *argv: str) -> subprocess.CompletedProcess:
    """``soclab ARGV`` in this process, from ``cwd``, with no database in the environment."""
    db = os.environ.pop("SOCLAB_DB", None)
    try:
        return soclab_here(*argv, cwd=cwd)
    finally:
        if db is not None:
            os.environ["SOCLAB_DB"] = db


def soclab(cwd: Path, *argv: str, closed_stdout: bool = False) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-c", "import sys; from soclab.cli.main import main; sys.exit(main())"]
    env = os.environ | {"SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}
    env.pop("SOCLAB_DB", None)
    if closed_stdout:
        proc = subprocess.Popen(
            [*cmd, *argv], cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
        )
        proc.stdout.close()  # `| head` that has exited
        err = proc.stderr.read().decode()
        return subprocess.CompletedProcess(argv, proc.wait(timeout=600), "", err)
    return subprocess.run(
        [*cmd, *argv], cwd=cwd, env=env, capture_output=True, text=True, timeout=900
    )


@pytest.mark.slow
def test_five_bots_through_the_readme_pilot(tmp_path):
    project = tmp_path / "pilot"
    project.mkdir()
    # 1. the pilot's folder: its database and the project file naming it
    assert soclab(project, "db", "init").returncode == 0
    assert (project / "soclab.toml").is_file() and (project / "data" / "soclab.sqlite").is_file()
    used: set[str] = set()  # the database each command names

    # 1-3. five participants play the study, one after the other
    for code in CODES:
        play = ["play", "--participant", code, "--agent", "bot", "--fast", "--study", str(STUDY)]
        if code in ("B01", "B02"):  # fresh processes; B02's stdout is a closed pipe
            res = soclab(project, *play, closed_stdout=code == "B02")
        else:
            res = soclab_in(project, *play)
        assert res.returncode == 0, res.stderr
        assert "Traceback" not in res.stderr
        used.add(database_of(res))
        if code == "B01":
            first = res.stdout.splitlines()[0]
            assert first.startswith(f"session of {code}: 5 runs (practice included): ")
            assert "unpaced (--fast): no breaks" in first and "frames dropped" not in res.stdout

    # 4. the sessions, all completed, one per code
    res = soclab_in(project, "db", "sessions", "--json")
    used.add(database_of(res))
    sessions = json.loads(res.stdout)
    assert sorted(s["participant"] for s in sessions) == CODES
    assert {s["status"] for s in sessions} == {"completed"}

    # 5. everyone fitted, one table (bots are not people: named, as `fit --all` takes humans)
    table = project / "fits.csv"
    fit = ["fit", *CODES, *FIT_SMALL, "--workers", "1", "--out", str(table), "--json"]
    res = soclab_in(project, *fit)
    assert res.returncode == 0, res.stderr
    used.add(database_of(res))
    doc = json.loads(res.stdout)
    assert doc["fitted"] == len(CODES)
    assert [row["code"] for row in doc["table"]] == CODES
    assert {row["runs"] for row in doc["table"]} == {4}  # the four trials, not the practice
    with table.open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["code"] for r in rows] == CODES and all(r["k_mean"] for r in rows)

    # 6. the report of one participant holds only that participant's runs
    res = soclab_in(project, "db", "runs", "--participant", "B03", "--json")
    b03_runs = {r["run"] for r in json.loads(res.stdout) if r["level"] != "practice"}
    out = project / "report-B03"
    res = soclab_in(project, "report", "--participant", "B03", "--out", str(out))
    assert res.returncode == 0, res.stderr
    doc = json.loads((out / "report.json").read_text())
    assert doc["crashes"]["n_runs"] == 4 and doc["study_ratings"]["n_ratings"] == 4
    with (out / "study_ratings.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {int(r["run_id"]) for r in rows} == b03_runs
    assert {r["participant"] for r in rows} == {"B03"}
    used.add(database_of(res))
    assert used == {"sqlite:///" + str(project / "data" / "soclab.sqlite")}
