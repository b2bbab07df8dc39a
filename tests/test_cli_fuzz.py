"""Fuzzing the command line's option parsing: no value crashes it or passes unchecked.

Random values — numbers of every size and sign, NaN and infinities in their
spellings, empty strings, text with control characters, non-ASCII digits and
lone surrogates (which is what a non-UTF-8 byte in argv becomes) — go into the
numeric and path options of every subcommand. The only outcomes allowed are a
successful parse, or exit status 2 with one line on stderr; never an exception.
The in-process part calls the real parser and its up-front checks (no work is
run); the slow part runs a few real commands end to end.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from soclab.cli.main import build_parser
from soclab.common.errors import BadInput

from tests.clirun import soclab_here

REPO = Path(__file__).resolve().parents[1]

#: (subcommand argv before the option, the option) for every numeric or path option.
OPTIONS: list[tuple[list[str], str]] = [
    *((["play", "--participant", "P001"], o) for o in (
        "--probe-every", "--break-seconds", "--seed", "--k", "--threshold", "--screenshot-dir",
    )),
    (["play"], "--participant"),
    *((["simulate", "--level", "a"], o) for o in ("--k", "--threshold", "--seeds", "--master-seed")),
    *((["paper"], o) for o in ("--seeds", "--workers", "--seed", "--out")),
    *((["replay", "1"], o) for o in ("--every", "--k", "--threshold", "--render")),
    (["replay"], ""),  # the RUN_ID positional
    *((["fit", "P001"], o) for o in (
        "--sim-reps", "--starts", "--popsize", "--maxiter", "--seed", "--workers",
    )),
    *((["recover"], o) for o in (
        "--n", "--reps", "--replications", "--n-baseline", "--design-seed", "--out",
        "--sim-reps", "--starts", "--popsize", "--maxiter", "--seed", "--workers",
    )),
    (["report"], "--out"),
    *((["levels", "screenshot", "a"], o) for o in ("--at", "--scale", "--out")),
    (["levels", "import-compas", "x.json"], "-o"),
    (["db", "export"], "--out"),
    (["bench"], "--only"),
]  # fmt: skip

NUMBER_WORDS = ["nan", "NaN", "-nan", "inf", "-inf", "+inf", "Infinity", "1e309", "-1e309",
                "0", "-0", "1", "-1", "0.5", "1.0", "1e3", "0x10", "1_000", "", " ", "٣",
                "2e-324", str(2**63), str(2**63 - 1), str(-(2**63)), "9" * 5000]  # fmt: skip

values = st.one_of(
    st.sampled_from(NUMBER_WORDS),
    st.integers(min_value=-(10**30), max_value=10**30).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.lists(st.floats(min_value=-2, max_value=2).map(str), min_size=1, max_size=3).map(",".join),
    st.text(max_size=40),  # includes control characters, newlines and non-ASCII text
    st.text(alphabet=st.characters(min_codepoint=0xDC80, max_codepoint=0xDCFF), max_size=4),
    st.sampled_from(
        ["/proc/x", "/dev/null", "/", ".", "a/b/c", "a_file/x", "x" * 300, "a/" * 3000]
    ),
)


@functools.cache
def parser() -> argparse.ArgumentParser:
    """``soclab``'s parser, built once: parsing keeps no state in it, and building it for
    each of the 2000 examples took longer than parsing them."""
    return build_parser()


def outcome(argv: list[str]) -> tuple[int, str]:
    """Parse ``argv`` as ``soclab`` would and run its up-front checks; nothing else."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            args = parser().parse_args(argv)
            for check in getattr(args, "checks", ()):
                check(args)
        except SystemExit as exc:
            return int(exc.code or 0), err.getvalue()
        except BadInput as exc:  # what main() turns into exit 2
            return 2, f"soclab: error: {exc}\n"
    return 0, err.getvalue()


@pytest.fixture(scope="module")
def scratch_cwd():
    """A throw-away working directory: path options are checked (not created) there."""
    old = os.getcwd()
    with tempfile.TemporaryDirectory() as d:
        os.chdir(d)
        Path("a_file").write_text("x")
        try:
            yield Path(d)
        finally:
            os.chdir(old)


@pytest.mark.parametrize(("prefix", "option"), OPTIONS, ids=[" ".join(p + [o]) for p, o in OPTIONS])
@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(value=values, joined=st.booleans())
def test_option_parsing_gives_a_value_or_one_line_exit_2(
    scratch_cwd, prefix, option, value, joined
):
    if "\0" in value:
        value = value.replace("\0", "")  # argv cannot hold NUL bytes
    if not option:
        argv = [*prefix, "--", value]
    elif joined or value.startswith("-"):
        argv = [*prefix, f"{option}={value}"]
    else:
        argv = [*prefix, option, value]
    status, err = outcome(argv)
    lines = err.strip().splitlines()
    if status == 0:
        assert not err
    else:
        assert status == 2 and len(lines) == 1, (argv, err)
        assert "Traceback" not in err
    assert sorted(p.name for p in scratch_cwd.iterdir()) == ["a_file"], "parsing wrote nothing"


def test_fuzz_covers_every_subcommand():
    """The list above names at least one option of every command with numbers or paths."""
    covered = {" ".join(p[:2] if p[0] in ("levels", "db") else p[:1]) for p, _ in OPTIONS}
    assert covered >= {
        "play", "simulate", "paper", "replay", "fit", "recover", "report",
        "levels screenshot", "levels import-compas", "db export", "bench",
    }  # fmt: skip


# ------------------------------------------------------------------ real commands
FAST_COMMANDS = [
    (["levels", "screenshot", "a", "--out", "{tmp}/shots"], ["--at", "--scale"]),
    (["simulate", "--level", "e", "--seeds", "1"], ["--master-seed", "--k"]),
]


@pytest.mark.slow
@pytest.mark.parametrize(("base", "options"), FAST_COMMANDS, ids=lambda x: " ".join(x)[:30])
@settings(
    max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    value=st.sampled_from(NUMBER_WORDS[:14] + ["12", "0.3", "4000", "3.5"]), which=st.integers(0, 1)
)
def test_real_commands_end_in_0_or_one_line_2(tmp_path, base, options, value, which):
    """End to end: a value the parser accepts must also run; one it refuses stops at once.

    The command runs in this process (tests/clirun.py), from ``tmp_path``: an exception
    that main() does not turn into a one-line exit propagates and fails the test."""
    argv = [a.replace("{tmp}", str(tmp_path)) for a in base] + [f"{options[which]}={value}"]
    proc = soclab_here(*argv, cwd=tmp_path)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode in (0, 2), proc.stderr
    if proc.returncode == 2:
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
