"""Bad command-line input, everywhere: one line naming the option and the value, exit 2.

Every numeric option refuses NaN, infinities and out-of-range values, and every
output location is checked, while the arguments are parsed: one line on stderr,
exit status 2, before any work starts. Most checks here call the real parser
in-process (fast); a few run the command to show that nothing is computed first.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import time
from pathlib import Path

import pytest
from soclab.cli.main import build_parser, main
from soclab.common import cliutil
from soclab.common.errors import BadInput

from tests.clirun import soclab_here

REPO = Path(__file__).resolve().parents[1]


def parse(argv: list[str]) -> tuple[int, str, argparse.Namespace | None]:
    """Parse ``argv`` with the real ``soclab`` parser and run its up-front checks.

    Returns (status, stderr, args): status 0 with the parsed arguments when they
    pass, else the exit status and what was printed. Nothing is run.
    """
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            args = build_parser().parse_args(argv)
            for check in getattr(args, "checks", ()):
                check(args)
        except SystemExit as exc:
            return int(exc.code or 0), err.getvalue(), None
        except BadInput as exc:
            return 2, f"soclab: error: {exc}\n", None
    return 0, err.getvalue(), args


def assert_one_line_exit_2(argv: list[str], *needles: str) -> str:
    status, err, _ = parse(argv)
    lines = err.strip().splitlines()
    assert status == 2, (argv, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.fixture
def afile(tmp_path: Path) -> Path:
    f = tmp_path / "a_file"
    f.write_text("x")
    return f


# ------------------------------------------------------------------ the argument types
@pytest.mark.parametrize(
    ("make", "good", "bad"),
    [
        (
            lambda: cliutil.positive_int("--n", 10),
            ["1", "10", " 7", "+3"],
            ["0", "11", "-1", "1.0", "1e3", "x", "", "nan", "0x10", "٣"],
        ),
        (lambda: cliutil.whole_number("--m", 0, 5), ["0", "5"], ["-1", "6", "9" * 40]),
        (
            lambda: cliutil.seed_int("--seed"),
            ["0", str(2**63 - 1)],
            ["-1", str(2**63), "inf", "1.5"],
        ),
        (
            lambda: cliutil.real_number("--t", 0.0, 10.0),
            ["0", "10", "1e-3", "2.5"],
            ["nan", "NaN", "inf", "-inf", "-0.1", "10.01", "1e400", "", "x"],
        ),
        (
            lambda: cliutil.real_number("--p", 0.0, above_minimum=True),
            ["1e-9", "1e300"],
            ["0", "-1", "nan", "inf"],
        ),
        (
            lambda: cliutil.unit_interval("--k"),
            ["0", "1", "0.5", "-0"],
            ["nan", "1.0000001", "inf", "-0.5"],
        ),
    ],
)
def test_argument_types_accept_good_and_refuse_bad_values(make, good, bad):
    parse_value = make()
    for text in good:
        parse_value(text)
    for text in bad:
        with pytest.raises(argparse.ArgumentTypeError) as exc:
            parse_value(text)
        assert "\n" not in str(exc.value)


def test_real_number_never_returns_nan_or_inf():
    value = cliutil.real_number("--x")("1e308")
    assert math.isfinite(value)
    with pytest.raises(argparse.ArgumentTypeError):
        cliutil.real_number("--x")("1e309")  # overflows to inf


def test_output_dir_checks_without_creating(tmp_path, afile):
    check = cliutil.output_dir("--out")
    new = tmp_path / "a" / "b"
    assert check(str(new)) == str(new) and not (tmp_path / "a").exists()
    assert check(str(tmp_path)) == str(tmp_path)
    for bad in (str(afile), str(afile / "sub"), "/proc/soclab-test", ""):
        with pytest.raises(argparse.ArgumentTypeError):
            check(bad)
    assert not list(tmp_path.glob(".soclab-write-check-*")), "the write probe is removed"
    with pytest.raises(argparse.ArgumentTypeError):
        cliutil.output_file("-o")(str(tmp_path))  # a directory is not a file


def test_every_numeric_option_uses_a_checking_type():
    """No option of any subcommand parses numbers with bare int/float (which take nan, -1)."""

    def walk(parser: argparse.ArgumentParser, path: str):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    yield from walk(sub, f"{path} {name}")
            else:
                yield path, action

    found = list(walk(build_parser(), "soclab"))
    assert len(found) > 60
    bare = [f"{p} {a.dest}" for p, a in found if a.type in (int, float)]
    assert not bare, f"options without a range check: {bare}"


# ------------------------------------------------------------------ bad values, option by option
@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["play", "--participant", "P001", "--break-seconds", "nan"], ["--break-seconds", "'nan'"]),
        (["play", "--participant", "P001", "--break-seconds", "1e12"], ["--break-seconds"]),
        (["play", "--participant", "P001", "--break-seconds", "-1"], ["--break-seconds"]),
        (["play", "--participant", "P001", "--probe-every", "nan"], ["--probe-every", "'nan'"]),
        (["play", "--participant", "P001", "--probe-every", "inf"], ["--probe-every", "'inf'"]),
        (["play", "--participant", "P001", "--probe-every", "0.001"], ["--probe-every"]),
        (["play", "--participant", "P001", "--seed", "-1"], ["--seed", "'-1'"]),
        (["play", "--participant", "P001", "--threshold", "nan"], ["--threshold", "'nan'"]),
        (["play", "--participant", "P001", "--model", "0.5,0.3"], ["--model", "use --k K"]),
        (["simulate", "--level", "a", "--params", "0.5,0.3"], ["--params", "use --k K"]),
        (["play", "--participant", "P001\n"], ["--participant", "'P001\\n'"]),
        (["levels", "screenshot", "a", "--at", "nan"], ["--at", "'nan'"]),
        (["levels", "screenshot", "a", "--at", "-inf"], ["--at"]),
        (["levels", "screenshot", "a", "--scale", "1e9"], ["--scale", "'1e9'"]),
        (["levels", "screenshot", "a", "--scale", "0"], ["--scale"]),
        (["simulate", "--level", "a", "--master-seed", "-5"], ["--master-seed", "'-5'"]),
        (["simulate", "--level", "a", "--seeds", str(10**20)], ["--seeds"]),
        (["simulate", "--level", "a", "--k", "nan"], ["--k", "'nan'"]),
        (["paper", "--seed", "-1"], ["--seed"]),
        (["paper", "--seeds", "100000000"], ["--seeds"]),
        (["fit", "P001", "--seed", "-3"], ["--seed"]),
        (["fit", "P001", "--sim-reps", "1e6"], ["--sim-reps"]),
        (["fit", "P001", "--workers", "100000"], ["--workers"]),
        (["recover", "--n-baseline", "-1"], ["--n-baseline", "-1"]),
        (["recover", "--design-seed", "nan"], ["--design-seed"]),
        (["recover", "--reps", "1,nan"], ["--reps", "'nan'"]),
        (["recover", "--reps", "1,100000"], ["--reps", "100000"]),
        (["recover", "--replications", "0"], ["--replications"]),
        (["replay", str(2**70)], ["RUN_ID"]),
        (["replay", "1", "--every", "0"], ["--every"]),
        (["replay", "1", "--k", "inf"], ["--k", "'inf'"]),
        (["replay", "1", "--params", "0.5,0.5"], ["--params", "use --k K"]),
        (["replay", "1", "--model", "0.5,0.5"], ["--model", "use --model --k K"]),
    ],
)
def test_bad_values_exit_2_with_one_line_naming_option_and_value(argv, needles):
    line = assert_one_line_exit_2(argv, *needles)
    assert line.count("--") <= 2 + sum(n.count("--") for n in needles), "named once, not twice"


def test_option_is_named_once_not_twice():
    line = assert_one_line_exit_2(["simulate", "--level", "a", "--seeds", "0"])
    assert line == "soclab simulate: error: --seeds must be a whole number in [1, 10000], got 0"


@pytest.mark.parametrize(
    "argv",
    [
        ["play", "--participant", "P001", "--screenshot-dir", "{file}/shots"],
        ["levels", "screenshot", "a", "--out", "{file}"],
        ["levels", "import-compas", "x.json", "-o", "{file}/x.toml"],
        ["paper", "--out", "{file}"],
        ["recover", "--out", "{file}"],
        ["replay", "1", "--render", "{file}/frames"],
        ["report", "--out", "{file}/r"],
        ["db", "export", "--out", "{file}"],
        ["paper", "--out", "/proc/soclab-out"],
    ],
)
def test_unwritable_output_is_refused_while_parsing(argv, afile):
    argv = [a.replace("{file}", str(afile)) for a in argv]
    option = next(a for a in argv if a in ("--out", "-o", "--render", "--screenshot-dir"))
    assert_one_line_exit_2(argv, option)


def test_recover_with_unwritable_out_fails_at_once(afile, tmp_path):
    """Before: it computed for minutes and failed when writing the results."""
    t0 = time.monotonic()
    proc = soclab_here("recover", "--out", str(afile))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "--out" in lines[0], proc.stderr
    assert time.monotonic() - t0 < 60  # parsing only; the work takes minutes


def test_screenshot_at_beyond_the_level_is_refused_before_any_picture(tmp_path, capsys):
    out = tmp_path / "shots"
    assert main(["levels", "screenshot", "a", "b", "--at", "1e9", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--at" in err[0] and "length" in err[0]
    assert not out.exists()


def test_simulate_caps_recorded_runs(tmp_path, capsys):
    db = f"sqlite:///{tmp_path / 'x.sqlite'}"
    assert main(["simulate", "--level", "a", "--seeds", "5000", "--db", db]) == 2
    assert "--seeds 5000" in capsys.readouterr().err
    assert not (tmp_path / "x.sqlite").exists(), "refused before the database is touched"


def test_good_values_still_parse():
    status, _, args = parse(
        [
            "play",
            "--participant",
            "P001",
            "--break-seconds",
            "0",
            "--probe-every",
            "2.5",
            "--seed",
            "7",
            "--k",
            "0.3",
            "--threshold",
            "0.7",
        ]
    )
    assert status == 0 and args.break_seconds == 0.0 and args.probe_every == 2.5
    assert args.seed == 7 and (args.k, args.threshold) == (0.3, 0.7)
    status, _, args = parse(["recover", "--reps", "1,3,10", "--n-baseline", "0"])
    assert status == 0 and args.reps == [1, 3, 10] and args.n_baseline == 0


# ------------------------------------------------------------------ report --participant
def test_report_for_an_unknown_participant_exits_2(tmp_path, capsys):
    from soclab.data.recorder import Recorder

    db = f"sqlite:///{tmp_path / 'r.sqlite'}"
    with Recorder(db) as rec:
        sid = rec.start_session("P001", "human", "run", 1, level_order=["a"])
        rec.end_session(sid)
    out = tmp_path / "rep"
    assert main(["--db", db, "report", "--participant", "NOBODY", "--out", str(out)]) == 2
    # the database line the command starts with, then the one error line
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and err[0].startswith("soclab: database: "), err
    assert "'NOBODY'" in err[1] and "no session" in err[1]
    assert not out.exists(), "nothing written for a typo"
    assert main(["--db", db, "report", "--participant", "P001\n", "--out", str(out)]) == 2
    assert main(["--db", db, "report", "--participant", "P001", "--out", str(out)]) == 0
    from soclab.data import read

    read.dispose()


# ------------------------------------------------------------------ identity
def test_codes_are_matched_in_full():
    from soclab.common.seeding import validate_code
    from soclab.data.store import validate_participant_code

    for check in (validate_code, validate_participant_code):
        assert check("P001") == "P001"
        for bad in ("P001\n", "P001\r\n", "\nP001", "P001 ", "P0\n01", "P", "x" * 33):
            with pytest.raises(BadInput):
                check(bad)


def test_seeds_use_the_whole_code_and_the_order_stays_balanced():
    from soclab.common.seeding import participant_number, run_seed
    from soclab.experiment.plan import level_order

    levels = ["a", "b", "c", "d", "e", "f"]
    codes = ["P001", "Q001", "p001", "P1", "P01"]
    seeds = {c: [run_seed(2021, c, 0, i) for i in range(7)] for c in codes}
    firsts = [s[0] for s in seeds.values()]
    assert len(set(firsts)) == len(codes), "no two codes share a disturbance schedule"
    assert all(len(set(s)) == 7 for s in seeds.values()), "no two positions share a seed"
    assert seeds["P001"] == [run_seed(2021, "P001", 0, i) for i in range(7)], "deterministic"
    assert run_seed(2021, "P001", 1, 0) != seeds["P001"][0], "a second session differs"
    # The order comes from the number only: the same cell for all five codes ...
    assert len({level_order(levels, participant_number(c))[0] for c in codes}) == 1
    # ... and consecutive numbers fill a balanced Latin square: every level at every
    # position, and every level directly after every other, equally often.
    orders = [level_order(levels, participant_number(f"P{n:03d}"))[1] for n in range(1, 13)]
    for pos in range(6):
        assert sorted(o[pos] for o in orders) == sorted(levels * 2)
    pairs = [(o[i], o[i + 1]) for o in orders for i in range(5)]
    assert all(pairs.count(p) == 2 for p in set(pairs)) and len(set(pairs)) == 30


def test_a_session_gets_whole_code_seeds(tmp_path):
    """The app stores the seeds it plays with: two codes with one number differ."""
    from soclab.common.seeding import run_seed

    assert run_seed(2021, "P007", 0, 0) != run_seed(2021, "Q007", 0, 0)
    with pytest.raises(BadInput):
        run_seed(2021, "P007\n", 0, 0)


def test_passwords_are_masked_in_the_play_summary_and_in_errors(monkeypatch):
    from soclab.data.db import display_url, parse_url
    from soclab.experiment.session import summary_line
    from soclab.experiment.session_setup import PlayOptions

    url = "postgresql+psycopg://lab:s3cr3t-pw@db.example:5432/soclab"
    for result in (0, 3):
        line = summary_line(result, PlayOptions(participant="P001", db=url))
        assert "s3cr3t" not in line and "lab:***@db.example" in line
    monkeypatch.setenv("SOCLAB_DB", url)
    assert "s3cr3t" not in summary_line(0, PlayOptions(participant="P001"))
    for bad in (
        "postgresql://lab:s3cr3t-pw@db.example:notaport/soclab",
        "mysql://lab:s3cr3t-pw@db.example/soclab",
        "postgresql+pg8000://lab:s3cr3t-pw@db.example/soclab",
    ):
        with pytest.raises(BadInput) as exc:
            parse_url(bad)
        assert "s3cr3t" not in str(exc.value) and "***" in str(exc.value)
    assert "s3cr3t" not in display_url("garbage://lab:s3cr3t-pw@x:y:z/")


def test_password_is_masked_when_the_server_is_unreachable():
    proc = soclab_here(
        "--db", "postgresql://lab:s3cr3t-pw@127.0.0.1:1/none",
        "play", "--participant", "P001", "--agent", "bot",
    )  # fmt: skip
    assert proc.returncode == 2 and "s3cr3t" not in proc.stderr + proc.stdout
    assert len(proc.stderr.strip().splitlines()) == 1


# ------------------------------------------------------------------ levels
def _bundled_copy(tmp_path: Path, change: bool) -> Path:
    from soclab.levels.registry import BUNDLED_DIR

    text = (BUNDLED_DIR / "a_cone_marked_light.toml").read_text(encoding="utf-8")
    if change:
        text = text.replace("strength = 30", "strength = 31", 1)
        assert "strength = 31" in text
    path = tmp_path / ("changed.toml" if change else "copy.toml")
    path.write_text(text, encoding="utf-8")
    return path


def test_a_level_file_cannot_take_a_bundled_id(tmp_path, capsys):
    from soclab.levels.registry import bundled_levels, load_level

    changed = _bundled_copy(tmp_path, change=True)
    with pytest.raises(BadInput) as exc:
        load_level(str(changed))
    msg = str(exc.value)
    assert "changed.toml" in msg and "'a_cone_marked_light'" in msg and "\n" not in msg
    assert main(["levels", "check", str(changed)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    # An exact copy is the bundled level itself: allowed, it pools rightly.
    same = load_level(str(_bundled_copy(tmp_path, change=False)))
    assert same.content_hash == bundled_levels()["a_cone_marked_light"].content_hash


def test_play_refuses_a_level_file_with_a_bundled_id(tmp_path):
    changed = _bundled_copy(tmp_path, change=True)
    db = f"sqlite:///{tmp_path / 'p.sqlite'}"
    proc = soclab_here(
        "--db", db, "play", "--participant", "P001", "--agent", "bot", "--levels", str(changed)
    )
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "bundled level" in lines[0]


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        (b"\xff\xfe{\x00}\x00", "not UTF-8"),
        (b'{"segments": {}, "speed": NaN}', "NaN"),
        (b'{"speed": 1' + b"0" * 5000 + b"}", "JSON"),
        (b"[" * 100000 + b"]" * 100000, "JSON"),
        (b'{"segments": {"0": [{"x": "a", "y": 0}, {"x": 1, "y": 2}]}}', "segments.0[0].x"),
        (b'{"segments": {"0": "line"}}', "segments.0"),
    ],
)
def test_bad_compas_files_give_one_line_and_write_nothing(tmp_path, content, needle):
    from soclab.levels.compas import import_compas

    src = tmp_path / "bad.json"
    src.write_bytes(content)
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(BadInput) as exc:
        import_compas(src, out)
    assert needle in str(exc.value) and "\n" not in str(exc.value)
    assert not list(out.iterdir())


def test_bad_compas_field_types_are_named(tmp_path):
    from soclab.levels.compas import import_compas

    walls = {
        "0": [{"x": 250, "y": 0}, {"x": 250, "y": 900}],
        "1": [{"x": 550, "y": 0}, {"x": 550, "y": 900}],
    }
    base = {"segments": walls, "speed": 6, "input_strength": 2, "distortion": []}
    for extra, needle in (
        (
            {"distortion": [{"dir": "toLeft", "start_y": 1, "height": "x", "strength": 1}]},
            "distortion[0].height",
        ),
        ({"distortion": ["zone"]}, "distortion[0]"),
        ({"obstacles": [{"x": 1, "y": 2}]}, "obstacles[0].radius"),
        ({"obstacles": {"x": 1}}, "'obstacles'"),
        ({"input_noise": [{"y": True, "modifier": 1}]}, "input_noise[0].y"),
        ({"start_x": 10**400}, "start_x"),
    ):
        src = tmp_path / "f.json"
        src.write_text(json.dumps({**base, **extra}))
        with pytest.raises(BadInput) as exc:
            import_compas(src, tmp_path)
        assert needle in str(exc.value), (needle, str(exc.value))
