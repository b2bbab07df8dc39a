"""A session's breaks and its duration, said before it starts; --fast has no breaks.

The bundled fitting protocol is the one docs/recovery/README.md recommends: the six
paper levels 20 times each.
"""

from __future__ import annotations

from collections import Counter

import pytest
from soclab.cli.main import main
from soclab.data import read
from soclab.experiment import session_time
from soclab.experiment.session_setup import PlayOptions, check_options, new_plan, study_file_of
from soclab.levels.registry import PAPER_LEVELS, PRACTICE_LEVEL, load_level
from soclab.levels.study import END_OF_TRIAL, expand, load_study

from tests.test_study_play import write_study

#: Two blocks of the two tiny levels (2.8 s each), long breaks between blocks.
STUDY = """
[study]
id = "timed"
breaks = { between_trials = 0.6, between_blocks = 1.5 }
[[blocks]]
name = "one"
levels = ["lv0.toml", "lv1.toml"]
probes = { level = false, after_trial = true }
[[blocks]]
name = "two"
levels = ["lv0.toml"]
probes = { level = false, after_trial = true }
"""


def plan_of(study: str | None, **kw):
    opts = PlayOptions(participant="P001", study=study, **kw)
    code, levels, practice, _ = check_options(opts)
    sf = study_file_of(opts)
    plan = new_plan(opts, code, 0, levels, practice, sf)
    return opts, plan, sf


def test_the_fitting_protocol_is_the_recommended_one():
    study = load_study("fitting")
    trials = expand(study, "P001")
    assert len(trials) == 120
    paper = {load_level(n).id for n in PAPER_LEVELS}
    assert Counter(t.base_level for t in trials) == {lv: 20 for lv in paper}
    for block in {t.block for t in trials}:  # every block plays every level equally often
        counts = Counter(t.base_level for t in trials if t.block == block)
        assert set(counts.values()) == {5} and set(counts) == paper
    assert all(t.after_trial for t in trials)
    assert all([p.name for p in t.level.probes] == [END_OF_TRIAL] for t in trials)
    assert len({t.seed for t in trials}) == 120
    assert study.spec.study.breaks.between_trials == 3
    assert study.spec.study.breaks.between_blocks == 60


def test_fitting_breaks_and_estimate():
    opts, plan, sf = plan_of("fitting")
    before = session_time.breaks(plan, opts.break_seconds, sf.spec.study.breaks)
    assert plan.order[0] == PRACTICE_LEVEL and before[0] == 0
    starts = [i for i in range(1, len(plan.order)) if before[i] == 60]
    assert starts == [1, 31, 61, 91]  # after the practice and before each later block
    assert set(before[1:]) == {3.0, 60.0}
    est = session_time.estimate(plan, before)
    play = sum(plan.levels[lv].duration for lv in plan.order)
    assert est.play_s == pytest.approx(play) and 45 * 60 < play < 46 * 60
    assert est.ratings == 120 + 2  # one per trial; the practice's probe and level-end question
    assert est.break_s == 116 * 3 + 4 * 60 and est.breaks == 120
    assert est.total_s == pytest.approx(play + 122 * session_time.RATING_S + 588)
    assert est.minutes() == 66
    line = est.line()
    assert line.startswith("121 runs (practice included): about 66 min: 45.5 min of play")
    assert "122 ratings (~5 s each)" in line and "120 breaks (at least 9.8 min together)" in line


def test_break_seconds_overrides_the_study_and_fast_has_none():
    opts, plan, sf = plan_of("fitting", break_seconds=0)
    assert set(session_time.breaks(plan, 0, sf.spec.study.breaks)) == {0}
    assert set(session_time.breaks(plan, 7, sf.spec.study.breaks)[1:]) == {7}
    assert set(session_time.breaks(plan, None, sf.spec.study.breaks, paced=False)) == {0}
    _, plain, _ = plan_of(None)  # the paper levels: --break-seconds, default 10
    assert session_time.breaks(plain, None)[1:] == [10.0] * 6
    est = session_time.estimate(plain, session_time.breaks(plain, None))
    assert est.ratings == 2 + 6 * 2  # a probe in each level and the level-end question
    fast = session_time.estimate(plain, [0.0] * 7, paced=False)
    assert "unpaced (--fast): no breaks" in fast.line()


def test_probe_every_adds_ratings():
    _, plain, _ = plan_of(None, probe_every=5.0)
    level = plain.levels[plain.order[1]]
    assert session_time.ratings_of(plain, 1, 5.0) == 2 + int(level.duration // 5)


def test_fast_session_has_no_breaks_and_no_frame_timing(tmp_path, capsys):
    path = write_study(tmp_path, STUDY.replace("0.6", "30").replace("1.5", "60"))
    db = f"sqlite:///{tmp_path / 'fast.sqlite'}"
    argv = ["--db", db, "play", "--participant", "B01", "--pilot", "--agent", "bot"]
    assert main([*argv, "--study", path, "--fast", "--no-practice"]) == 0
    out = capsys.readouterr().out
    first = out.splitlines()[0]
    assert first.startswith("session of B01: 3 runs: ") and "unpaced (--fast): no breaks" in first
    assert "frames dropped" not in out
    sess = read.sessions(db).iloc[0]
    assert sess["config"]["breaks_s"] == [0.0, 0.0, 0.0]
    runs = read.run_summary(db)
    elapsed = (sess["ended_at"] - sess["started_at"]).total_seconds()
    assert elapsed < 30  # a 30 s break between trials and a 60 s one between blocks: none
    summaries = read.runs(db)["summary"]
    for s in summaries:
        assert not s["paced"] and "dropped_frames" not in s
        assert not any(k.startswith("frame_interval") for k in s)
    assert len(runs) == 3
    read.dispose()


@pytest.mark.slow  # three trials and two breaks in real time: about 13 s
def test_paced_session_keeps_the_study_breaks_and_says_how_long(tmp_path, capsys):
    path = write_study(tmp_path, STUDY)
    db = f"sqlite:///{tmp_path / 'paced.sqlite'}"
    argv = ["--db", db, "play", "--participant", "B02", "--pilot", "--agent", "bot"]
    assert main([*argv, "--study", path, "--no-practice"]) == 0
    out = capsys.readouterr().out
    first = out.splitlines()[0]
    assert first.startswith("session of B02: 3 runs: about 1 min: 0.1 min of play")
    assert "3 ratings (~1 s each), 2 breaks" in first  # a bot answers at once
    assert "% frames dropped" in out
    assert read.sessions(db).iloc[0]["config"]["breaks_s"] == [0.0, 0.6, 1.5]
    runs = read.runs(db)
    gaps = [
        (b - a).total_seconds()
        for a, b in zip(runs["ended_at"].iloc[:-1], runs["started_at"].iloc[1:], strict=True)
    ]
    assert gaps[0] >= 0.6 and gaps[1] >= 1.5  # the least break, within and between blocks
    read.dispose()
