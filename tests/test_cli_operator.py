"""The operator's command line: output into a pipe that closes early ends quietly, and a
misspelt option is named with the nearest real one, for every subcommand.
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
from pathlib import Path

import pytest
from soclab.cli.main import main
from soclab.common import pipes

REPO = Path(__file__).resolve().parents[1]


def problems(stderr: str) -> list[str]:
    """What stderr says besides the line naming the database every command prints."""
    return [line for line in stderr.splitlines() if not line.startswith("soclab: database:")]


def _soclab(*argv: str) -> list[str]:
    return [sys.executable, "-c", "import sys; from soclab.cli.main import main; "
            "sys.exit(main())", *argv]  # fmt: skip


@pytest.fixture
def empty_db(tmp_path: Path) -> str:
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    assert main(["--db", url, "db", "init"]) == 0
    return url


@pytest.mark.parametrize("argv", [["levels", "list"], ["db", "runs"], ["db", "sessions"]])
def test_closed_pipe_ends_quietly(argv, empty_db, tmp_path):
    """The reader is gone before the first line is written: no traceback, status 141."""
    env = os.environ | {"SOCLAB_DB": empty_db}
    proc = subprocess.Popen(
        _soclab(*argv), stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path, env=env
    )
    proc.stdout.close()  # like `| head` that has already exited
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == pipes.BROKEN_PIPE_STATUS, err
    assert problems(err) == [], err


@pytest.mark.parametrize("argv", ["levels list", "db runs"])
def test_piped_into_head(argv, empty_db, tmp_path):
    cmd = " ".join(f"'{a}'" for a in _soclab(*argv.split())) + " | head -1"
    res = subprocess.run(
        ["bash", "-c", cmd],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=os.environ | {"SOCLAB_DB": empty_db},
        timeout=120,
    )
    assert res.returncode == 0 and problems(res.stderr) == [], res.stderr
    assert len(res.stdout.splitlines()) == 1


def test_say_survives_a_closed_pipe(monkeypatch):
    """A session's terminal lines are dropped when the pipe closes; the session goes on."""

    class Closed(io.StringIO):
        def write(self, text: str) -> int:
            raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(sys, "stdout", Closed())
    pipes.say("level 1 of 6 started")  # no exception
    pipes.say("level 1 of 6 completed")


def _error(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            status = main(argv)
        except SystemExit as exc:
            status = int(exc.code or 0)
    return status, err.getvalue()


@pytest.mark.parametrize(
    "argv, line",
    [
        (
            ["play", "--participnt", "P001"],
            "soclab play: error: unknown option --participnt; did you mean --participant?",
        ),
        (
            ["play", "--participant", "P001", "--fsat"],
            "soclab play: error: unknown option --fsat; did you mean --fast?",
        ),
        (
            ["db", "runs", "--partcipant", "P001"],
            "soclab db runs: error: unknown option --partcipant; did you mean --participant?",
        ),
        (
            ["report", "--particpant=P001"],
            "soclab report: error: unknown option --particpant; did you mean --participant?",
        ),
        (
            ["simulate", "--level", "a", "--seeds", "2", "--jsno"],
            "soclab simulate: error: unknown option --jsno; did you mean --json?",
        ),
        (["--dbb", "x", "db", "runs"], "soclab: error: unknown option --dbb; did you mean --db?"),
    ],
)
def test_option_typo_names_the_nearest_option(argv, line):
    status, err = _error(argv)
    assert status == 2
    assert err.strip().splitlines() == [line]


def test_subcommand_typo_names_the_nearest_command():
    status, err = _error(["plya", "--participant", "P001"])
    assert status == 2 and len(err.strip().splitlines()) == 1
    assert "invalid choice: 'plya'" in err and "did you mean 'play'?" in err


def test_far_typo_says_where_to_look():
    status, err = _error(["levels", "list", "--zzzzzz"])
    assert status == 2
    assert (
        err.strip()
        == "soclab levels list: error: unknown option --zzzzzz (see soclab levels list --help)"
    )


def test_abbreviations_and_negative_values_are_not_typos():
    """argparse's unique prefixes stay valid, and a negative number is a value."""
    from soclab.cli.main import build_parser

    args = build_parser().parse_args(["play", "--particip", "P001", "--fast", "--agent", "bot"])
    assert args.participant == "P001"
    status, err = _error(["simulate", "--level", "a", "--k", "-1"])
    assert status == 2 and "unknown option" not in err, err


FIGURES = {
    "engine_batch": 1000,
    "engine_ship_ticks_per_s": 2_351_234,
    "engine_target_ship_ticks_per_s": 2_000_000,
    "recorder_tick_mean_ms": 0.029181536666666664,
    "recorder_tick_target_ms": 0.5,
    "recorder_bulk_frames_per_s": 85_000.3,
    "recorder_bulk_target_frames_per_s": 100_000,
}


def test_bench_prints_targets_and_verdicts(monkeypatch, capsys):
    import soclab.cli.bench as bench

    monkeypatch.setattr(bench, "benches", lambda: {"engine": lambda: dict(FIGURES)})
    assert main(["bench", "--only", "engine"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["figure", "measured", "target", "verdict"]
    rows = {line.split("  ")[0]: line.split() for line in lines[1:4]}
    assert rows["engine, batch of 1000 ships"][-4:] == [">=", "2,000,000", "ship-ticks/s", "pass"]
    assert "2,351,234" in lines[1]
    tick = next(line for line in lines if line.startswith("recording, mean cost"))
    assert "0.0292 ms" in tick and tick.endswith("pass")  # not 0.029181536666666664
    bulk = next(line for line in lines if line.startswith("recording, bulk"))
    assert "85,000 frames/s" in bulk and bulk.endswith("FAIL")
    assert "  engine_batch" in "\n".join(lines)  # the other figures follow

    assert main(["bench", "--only", "engine", "--json"]) == 0
    import json

    doc = json.loads(capsys.readouterr().out)
    assert doc["engine_pass"] is True and doc["recorder_tick_pass"] is True
    assert doc["recorder_bulk_pass"] is False
    assert doc["engine_target_ship_ticks_per_s"] == 2_000_000  # the targets stay in it
    assert "model_single_pass" not in doc  # not measured, no verdict
