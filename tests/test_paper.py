"""``soclab paper``: smoke run, determinism, the claim rules, bad input."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from soclab.analysis.measures import (
    ACTR_STEP_S,
    finite_mean,
    soc_around_monitor_selections,
    strategy_changes,
)
from soclab.analysis.paper import bases as paper_bases
from soclab.analysis.paper import conditions, constants
from soclab.analysis.paper import report_sections as paper_report_sections
from soclab.analysis.paper import run as paper
from soclab.analysis.paper import stats as paper_stats
from soclab.analysis.paper import tables as paper_tables
from soclab.analysis.paper.wilcoxon import wilcoxon as paired_wilcoxon
from soclab.common.errors import BadInput

REPO = Path(__file__).resolve().parents[1]


def main_status(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """Exit status and stderr of ``soclab ARGV`` run in this process (argparse exits too)."""
    from soclab.cli.main import main

    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().err


def soclab(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "soclab.cli.main", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


#: A machine path in text: a POSIX path of 2+ components or a Windows drive path.
MACHINE_PATH = re.compile(r"(?<![\w.:/])/(?:[\w.-]+/)+[\w.-]*|\b[A-Za-z]:\\")


@pytest.mark.slow
def test_paper_seeds_2_smoke(tmp_path):
    """The CI smoke test: the whole pipeline on 2 seeds per cell, both noise settings."""
    db = f"sqlite:///{tmp_path / 'paper.sqlite'}"
    out = tmp_path / "out"
    # one worker: the pool's results do not depend on its size (the test below), and two
    # pool processes would each start soclab and load its kernels beside the suite's workers
    argv = ["paper", "--seeds", "2", "--workers", "1", "--out", str(out), "--json"]
    proc = soclab("--db", db, *argv, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["noise"] == ["off", "on"] and doc["ccl"] == ["compas"]
    assert doc["settings"] == ["off", "on"]
    assert doc["n_runs"] == 2 * 10 * 6 * 2
    for name in ("report.md", "cells.csv", "k_effect.csv", "runs.csv", "results.png",
                 "results.svg", "dynamics.png", "dynamics.svg", "results-noise-free.png",
                 "results-noise-free.svg", "dynamics-noise-free.png",
                 "dynamics-noise-free.svg"):  # fmt: skip
        assert (out / name).stat().st_size > 0, name
    cells = pd.read_csv(out / "cells.csv")
    assert cells.columns[0] == "noise" and cells.groupby("noise").size().to_dict() == {
        "off": 60,
        "on": 60,
    }
    assert set(cells["n_seeds"]) == {2}
    assert cells.groupby(["noise", "condition"]).size().eq(6).all()
    runs = pd.read_csv(out / "runs.csv")
    assert runs.groupby("noise").size().to_dict() == {"off": 120, "on": 120}
    assert set(runs["ccl"]) == {"compas"} and set(cells["ccl"]) == {"compas"}
    assert set(constants.EXTRA_MEASURES) <= set(runs.columns)
    # the selections that monitoring triggered are some of all the CCL's selections
    assert (runs["monitor_selections"] <= runs["strategy_selections"]).all()
    # both settings meet the same seeds; the noise changes the runs
    off, on = (runs[runs["noise"] == s].reset_index(drop=True) for s in ("off", "on"))
    assert off["seed"].tolist() == on["seed"].tolist()
    assert not np.allclose(off["mean_ll_soc"], on["mean_ll_soc"])
    report = (out / "report.md").read_text()
    assert "results.png" in report and "results-noise-free.png" in report
    assert "dynamics.png" in report and "dynamics-noise-free.png" in report
    # the claims table rules on every claim under both settings, side by side
    assert "| # | claim (paper §4.2) | Noise-free | Default noise |" in report
    # every claim at the default 10 ms steps, then those that use strategy changes at
    # 50 ms steps and around the model's monitor-triggered selections
    assert [c["key"] for c in doc["claims"]["off"]] == [
        "1", "2", "3", "4", "5", "6", "7", "2@50ms", "3@50ms", "4@50ms", "6@50ms", "7@50ms",
        "2@monitor", "6@monitor", "7@monitor",
    ]  # fmt: skip
    for c_off, c_on in zip(doc["claims"]["off"], doc["claims"]["on"], strict=True):
        for c in (c_off, c_on):
            assert c["verdict"].split()[0] in {"holds", "does", "partly", "not"}, c
        row = (
            f"| {paper_bases.claim_label(c_off)} | {c_off['claim']} | **{c_off['verdict']}** — "
            f"{c_off['summary']} | **{c_on['verdict']}** — {c_on['summary']} |"
        )
        assert row in report
    assert "| 4 (50 ms steps) |" in report and "| 4 (10 ms steps) |" not in report
    assert "| 2 (monitor-triggered selections) |" in report
    # each per-level table has one row per condition, in the grid's order, filled
    per_level = report.split("## Per level")[1].split("## Limits")[0]
    conditions = list(dict.fromkeys(cells.sort_values("condition_index")["condition"]))
    for title in ("### Noise-free", "### Default noise"):
        block = per_level.split(title)[1]
        crashes = block.split("**crashes**")[1].split("\n\n")[1].splitlines()[2:]
        assert [row.split(" | ")[0].strip("| ") for row in crashes] == conditions
        assert all("–" not in row for row in crashes)
    # the K-effect table: one row per level x K, per setting, in the report and the CSV
    keff = pd.read_csv(out / "k_effect.csv")
    assert len(keff) == 2 * 6 * 3 and not keff.duplicated(["noise", "level_id", "k"]).any()
    assert set(keff["k"]) == set(constants.KS) and set(keff["n_thresholds"]) == {3}
    k_section = report.split("## Effect of K per level")[1].split("## Figures")[0]
    for title in ("### Noise-free", "### Default noise"):
        table = k_section.split(title)[1].split("\n\n")[1].splitlines()
        assert table[0].startswith("| level | K | crashes | strategy changes | mean LL SoC")
        body = [r.split(" | ")[:2] for r in table[2:]]
        levels = sorted(cells["level_id"].unique())
        assert body == [[f"| {lv}", f"{k:g}"] for lv in levels for k in constants.KS]
    # no machine path, no citation of the design reference outside the repository
    assert str(tmp_path) not in report and "sqlite://" not in report
    assert MACHINE_PATH.findall(report) == []
    assert "SPEC" not in report
    from soclab.data import read

    sessions = read.sessions(db)
    summ = sessions[sessions["summaries_only"]]
    assert len(summ) == 20
    stored = read.runs(db)
    bulk = stored[stored["session_id"].isin(summ["id"])]
    assert len(bulk) == 240
    assert {s["noise"] for s in bulk["summary"]} == {"off", "on"}
    assert {s["ccl"] for s in bulk["summary"]} == {"compas"}
    assert {"crashes", "strategy_changes", "ll_soc_before"} <= set(bulk.iloc[0]["summary"])
    # the example runs are stored in full, per setting
    ex_ids = doc["database"]["example_run_ids"]
    assert set(ex_ids) == {"off", "on"}
    frames = read.frames(ex_ids["off"]["a"], db=db)
    assert len(frames) > 1000 and len(read.model_frames(ex_ids["off"]["a"], db=db)) == len(frames)


def test_machine_path_pattern_catches_paths_and_spares_relative_names():
    assert MACHINE_PATH.findall("db at /tmp/x/paper.sqlite here")
    assert MACHINE_PATH.findall("(/home/me/out)")
    assert MACHINE_PATH.findall(r"C:\\data")
    assert not MACHINE_PATH.findall("see docs/design.md §5, results.png and model/NOTES.md")
    assert not MACHINE_PATH.findall("ratio 1/2 and 0.3/0.7, K ∈ {0.3, 0.5}")


@pytest.mark.slow
def test_same_seeds_same_results_whatever_the_workers():
    conds = [
        c
        for noise in (False, True)
        for c in conditions.paper_conditions(ks=(0.5,), thresholds=(0.3, 0.7), noise=noise)
    ]
    kw = {"conditions": conds, "levels": ["c_cone_stochastic"], "progress": False}
    one = paper.run_grid(3, master_seed=5, workers=1, **kw)
    two = paper.run_grid(3, master_seed=5, workers=2, **kw)
    pd.testing.assert_frame_equal(one, two)
    other = paper.run_grid(3, master_seed=6, workers=1, **kw)
    assert not set(other["seed"]) & set(one["seed"])
    # common random numbers: every condition of both noise settings meets the same seeds
    assert one.groupby(["noise", "condition"])["seed"].apply(tuple).nunique() == 1
    assert one["mean_ll_soc"].to_numpy().tolist() != other["mean_ll_soc"].to_numpy().tolist()
    # noise-free rows first (the order of the conditions), each setting with its own runs
    assert one["noise"].tolist() == ["off"] * 9 + ["on"] * 9
    off, on = (one[one["noise"] == s].reset_index(drop=True) for s in ("off", "on"))
    assert off["condition"].tolist() == on["condition"].tolist()
    assert not np.allclose(off["mean_ll_soc"], on["mean_ll_soc"])


def test_noise_settings_build_noise_free_and_default_setups():
    both = conditions.study_conditions(conditions.noise_settings("both"))
    assert [c.noise for c in both] == ["off"] * 10 + ["on"] * 10
    for off, on in zip(both[:10], both[10:], strict=True):
        assert off.name == on.name
        assert off.params == on.params.without_noise()
        assert on.params.noisy and not off.params.noisy
    assert [c.noise for c in conditions.study_conditions(conditions.noise_settings("on"))] == [
        "on"
    ] * 10
    with pytest.raises(BadInput, match="--noise"):
        conditions.noise_settings("loud")


def test_ccl_settings_build_the_model_with_and_without_compas_mechanisms():
    both = conditions.study_conditions(("on",), conditions.ccl_settings("both"))
    assert [c.ccl for c in both] == ["compas"] * 10 + ["paper"] * 10
    assert [c.setting for c in both] == ["on"] * 10 + ["on-paper-ccl"] * 10
    for compas, paper_ccl in zip(both[:10], both[10:], strict=True):
        assert compas.name == paper_ccl.name
        assert paper_ccl.params == compas.params.without_compas_ccl()
        if compas.params.uses_ccl:
            assert compas.params.soc_boost > 0 and paper_ccl.params.soc_boost == 0
    assert conditions.ccl_settings("compas") == ("compas",)
    assert constants.split_setting("off-paper-ccl") == ("off", "paper")
    assert constants.split_setting("on") == ("on", "compas")
    assert constants.setting_label("off-paper-ccl") == "noise-free, paper's CCL"
    with pytest.raises(BadInput, match="--ccl"):
        conditions.ccl_settings("actr")


def test_example_run_is_the_grid_run_and_scored_by_the_shared_measure():
    (ex,) = paper.simulate_examples(master_seed=9, examples=[("a", "b", 0.5, 0.5, 1)])
    grid = paper.run_grid(
        2,
        master_seed=9,
        workers=1,
        conditions=conditions.paper_conditions(ks=(0.5,), thresholds=(0.5,)),
        levels=["a_cone_marked_light", "b_obstacles_left_center"],
        progress=False,
    )
    row = grid[(grid["level_id"] == "b_obstacles_left_center") & (grid["seed_index"] == 1)]
    row = row[row["variant"] == "full"].iloc[0]
    assert row["seed"] == ex.seed
    n = int(ex.result.ticks[0])
    u = ex.result.traces["input"][:n, 0]
    changes = strategy_changes(u, step_s=0.01)
    assert row["strategy_changes"] == changes.size == ex.change_times.size
    np.testing.assert_allclose(ex.change_times, changes + paper.DT)
    # (a held run to score at the default 10 ms steps; at 50 ms no submovement of b is held)
    assert strategy_changes(u, count_first=True).size >= 1
    assert strategy_changes(u, step_s=ACTR_STEP_S, count_first=True).size == 0
    assert row["mean_ll_soc"] == pytest.approx(float(ex.result.mean_ll_soc[0]))
    # the 50 ms count and the SoC around monitor-triggered selections are the shared
    # measures' too
    assert row["strategy_changes_50ms"] == strategy_changes(u, step_s=ACTR_STEP_S).size
    before, after = soc_around_monitor_selections(
        np.arange(1, n + 1), ex.result.traces["ll_soc"][:n, 0], ex.result.events[0]
    )
    assert row["monitor_selections"] == before.size
    assert row["ll_soc_after_monitor"] == pytest.approx(finite_mean(after), nan_ok=True)


# --------------------------------------------------------------- claim rules
def synthetic_runs(
    changes_by_t: dict[float, float], crashes_by_k: dict[float, float], seed: int = 0
) -> pd.DataFrame:
    """A fake grid with chosen effects: changes grow with threshold, crashes depend on K."""
    rng = np.random.default_rng(seed)
    rows = []
    for ci, cond in enumerate(conditions.paper_conditions()):
        p = cond.params
        for li, lid in enumerate("abcdef"):
            for s in range(10):
                k = p.k if p.k is not None else np.nan
                t = p.threshold if p.threshold is not None else np.nan
                lam = changes_by_t.get(t, 2.0) + 0.3 * li
                ll_before = 0.4 + 0.02 * rng.standard_normal()
                rows.append(
                    {
                        "condition": cond.name,
                        "condition_index": ci,
                        "variant": p.variant,
                        "k": k,
                        "threshold": t,
                        "level_id": lid,
                        "level_index": li,
                        "seed_index": s,
                        "seed": s,
                        "crashes": rng.poisson(crashes_by_k.get(k, 0.0)),
                        "strategy_changes": rng.poisson(lam),
                        "strategy_selections": rng.poisson(lam),
                        "mean_ll_soc": 0.90
                        + 0.01 * (t if np.isfinite(t) else 0)
                        + 0.005 * rng.random(),
                        "mean_hl_soc": 0.95
                        + 0.01 * (t if np.isfinite(t) else 0)
                        + 0.005 * rng.random(),
                        "ll_soc_before": ll_before,
                        "ll_soc_after": ll_before + 0.3,
                        "hl_soc_before": 0.8,
                        "hl_soc_after": 0.85 + 0.01 * rng.random(),
                        "ticks": 1400,
                        "strategies": "a",
                    }
                )
    return pd.DataFrame(rows)


def verdicts(runs: pd.DataFrame) -> dict[int, dict]:
    return {c["id"]: c for c in paper_stats.evaluate_claims(runs)}


def test_claims_on_another_basis_read_that_basis_columns():
    runs = synthetic_runs({0.3: 1.0, 0.5: 3.0, 0.7: 6.0}, {})
    # at 50 ms steps the threshold has no effect and SoC falls after a change; around
    # monitor selections SoC rises as on the main (10 ms) basis
    runs["strategy_changes_50ms"] = 4
    runs["monitor_selections"] = runs["strategy_selections"]
    for layer in ("ll", "hl"):
        runs[f"{layer}_soc_before_50ms"] = runs[f"{layer}_soc_after"]
        runs[f"{layer}_soc_after_50ms"] = runs[f"{layer}_soc_before"]
        runs[f"{layer}_soc_before_monitor"] = runs[f"{layer}_soc_before"]
        runs[f"{layer}_soc_after_monitor"] = runs[f"{layer}_soc_after"]
    claims = {c["key"]: c for c in paper_bases.evaluate_all(runs)}
    assert claims["2"]["verdict"] == "holds" and claims["2@monitor"]["verdict"] == "holds"
    assert claims["2@50ms"]["verdict"] == "does not hold"
    assert claims["3"]["extra"]["parts"]["more strategy changes"] == "holds"
    assert claims["3@50ms"]["extra"]["parts"]["more strategy changes"] == "does not hold"
    assert "3@monitor" not in claims and "5@50ms" not in claims and "3@10ms" not in claims
    assert paper_bases.claim_label(claims["4@50ms"]) == "4 (50 ms steps)"
    assert paper_bases.claim_label(claims["4"]) == "4" and claims["4"]["basis"] == "10ms"


def test_claim_rules_see_a_real_effect_and_refuse_a_missing_one():
    strong = verdicts(
        synthetic_runs({0.3: 1.0, 0.5: 3.0, 0.7: 6.0}, {0.3: 0.8, 0.5: 0.1, 0.7: 0.8})
    )
    assert strong[1]["verdict"] == "holds" and strong[2]["verdict"] == "holds"
    assert strong[3]["extra"]["parts"]["more strategy changes"] == "holds"
    assert strong[3]["extra"]["parts"]["higher LL SoC"] == "holds"
    assert strong[3]["extra"]["parts"]["not fewer crashes"] == "holds"
    assert strong[5]["verdict"] == "holds"  # K = 0.5 crashes least, and crashes are common
    none = verdicts(synthetic_runs({}, {}))
    assert none[3]["extra"]["parts"]["more strategy changes"] == "does not hold"
    assert none[4]["verdict"] == "does not hold"
    assert none[5]["verdict"] == "not testable"  # nobody crashes
    assert "not testable" in none[6]["verdict"]
    worse = verdicts(synthetic_runs({}, {0.3: 0.2, 0.5: 1.5, 0.7: 0.2}))
    assert worse[5]["verdict"] == "does not hold"
    # a grid in which the measure counts no change has no SoC before or after one
    unchanged = synthetic_runs({}, {})
    for col in ("ll_soc_before", "ll_soc_after", "hl_soc_before", "hl_soc_after"):
        unchanged[col] = np.nan
    no_change = verdicts(unchanged)[2]
    assert no_change["verdict"] == "not testable"
    assert "no condition×level cell has a strategy change" in no_change["summary"]
    assert verdicts(unchanged)[7]["verdict"] == "not testable"


def test_k_effect_table_pools_thresholds_per_seed_one_row_per_level_and_k():
    runs = synthetic_runs({0.3: 1.0, 0.5: 3.0, 0.7: 6.0}, {0.3: 0.8, 0.5: 0.1, 0.7: 0.8})
    table = paper_tables.k_effect_table(runs)
    assert len(table) == 6 * 3
    assert table[["level_id", "k"]].values.tolist() == [
        [lv, k] for lv in "abcdef" for k in constants.KS
    ]
    assert set(table["n_seeds"]) == {10} and set(table["n_thresholds"]) == {3}
    # by hand: per seed the mean over the three thresholds, then mean and CI over seeds
    sel = runs[(runs["variant"] == "full") & (runs["level_id"] == "c") & (runs["k"] == 0.7)]
    per_seed = sel.groupby("seed_index")["strategy_changes"].mean().to_numpy()
    row = table[(table["level_id"] == "c") & (table["k"] == 0.7)].iloc[0]
    assert row["strategy_changes_mean"] == pytest.approx(per_seed.mean())
    half = stats.t.ppf(0.975, 9) * per_seed.std(ddof=1) / np.sqrt(10)
    assert row["strategy_changes_ci95"] == pytest.approx(half)
    # the crash effect built into the runs shows: K = 0.5 crashes least on every level
    crashes = table.pivot(index="level_id", columns="k", values="crashes_mean")
    assert (crashes[0.5] < crashes[0.3]).all() and (crashes[0.5] < crashes[0.7]).all()
    md = paper_report_sections.k_effect_markdown(table).splitlines()
    assert len(md) == 2 + 18 and md[2].startswith("| a | 0.3 | ")


def test_database_is_named_without_its_path():
    text = paper_report_sections.database_text
    assert text("sqlite:////srv/lab/data/soclab.sqlite") == "SQLite file `soclab.sqlite`"
    assert text("sqlite://") == "an in-memory SQLite database"
    pg = text("postgresql+psycopg://ann:***@db.lab.example:5432/soclab")
    assert pg == "postgresql database `soclab`"


def test_wilcoxon_handles_ties_and_no_difference():
    same = paired_wilcoxon([1, 2, 3], [1, 2, 3])
    assert same["p"] == 1.0 and same["n_nonzero"] == 0
    res = paired_wilcoxon(np.arange(10) + 1.0, np.zeros(10))
    assert res["p"] < 0.01 and res["frac_a_gt_b"] == 1.0
    nan = paired_wilcoxon([1.0, np.nan, 3.0], [0.0, 1.0, np.nan])
    assert nan["n"] == 1


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    "args, expect",
    [
        (["--seeds", "0"], "--seeds"),
        (["--workers", "x"], "--workers"),
        (["--seed", "-1"], "--seed"),
        (["--noise", "loud"], "--noise"),
        (["--no-noise", "--noise", "on"], "--noise"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys, args, expect):
    code, err = main_status(["paper", *args, "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and expect in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_out_that_is_a_file_is_bad_input(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    db = f"sqlite:///{tmp_path / 'x.sqlite'}"
    code, err = main_status(["--db", db, "paper", "--seeds", "1", "--out", str(f)], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "--out" in lines[0]
    assert f.read_text() == "x" and not (tmp_path / "x.sqlite").exists()


def test_no_noise_is_noise_off_and_both_is_the_default():
    import argparse

    from soclab.cli import paper as paper_cli

    parser = argparse.ArgumentParser()
    paper_cli.add_parser(parser.add_subparsers())
    assert parser.parse_args(["paper"]).noise == "both"
    assert parser.parse_args(["paper", "--no-noise"]).noise == "off"
    assert parser.parse_args(["paper", "--noise", "off"]).noise == "off"
    assert parser.parse_args(["paper", "--noise", "on"]).noise == "on"


@pytest.mark.slow
def test_ccl_both_rules_on_each_ccl_setting_side_by_side(tmp_path):
    doc = paper.run_paper(
        1, tmp_path, workers=1, record=False, progress=False, noise="on", ccl="both"
    )
    assert doc["settings"] == ["on", "on-paper-ccl"] and doc["n_runs"] == 120
    report = (tmp_path / "report.md").read_text()
    assert "--noise on --ccl both" in report
    assert (
        "| # | claim (paper §4.2) | Default noise, COMPAS CCL | Default noise, paper's CCL |"
        in (report)
    )
    for name in ("results.png", "dynamics.png", "results-paper-ccl.png", "dynamics-paper-ccl.png"):
        assert (tmp_path / name).exists(), name
    cells = pd.read_csv(tmp_path / "cells.csv")
    assert list(cells.columns[:2]) == ["noise", "ccl"]
    assert cells.groupby("ccl").size().to_dict() == {"compas": 60, "paper": 60}
    runs = pd.read_csv(tmp_path / "runs.csv")
    compas, paper_ccl = (runs[runs["ccl"] == c].reset_index(drop=True) for c in ("compas", "paper"))
    assert compas["seed"].tolist() == paper_ccl["seed"].tolist()
    # the baseline has no CCL: the same runs in both settings; the full model differs
    base = compas["variant"] == "baseline"
    assert compas.loc[base, "mean_ll_soc"].tolist() == paper_ccl.loc[base, "mean_ll_soc"].tolist()
    assert not np.allclose(compas.loc[~base, "mean_hl_soc"], paper_ccl.loc[~base, "mean_hl_soc"])
