"""``soclab paper``: smoke run, determinism, the claim rules, bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from soclab.analysis import paper, paper_stats
from soclab.analysis.measures import strategy_changes

REPO = Path(__file__).resolve().parents[1]


def soclab(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "soclab.experiment.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def test_paper_seeds_2_smoke(tmp_path):
    """The CI smoke test: the whole pipeline on 2 seeds per cell."""
    db = f"sqlite:///{tmp_path / 'paper.sqlite'}"
    out = tmp_path / "out"
    proc = soclab("--db", db, "paper", "--seeds", "2", "--out", str(out), "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["n_runs"] == 10 * 6 * 2
    for name in ("report.md", "cells.csv", "runs.csv", "results.png", "results.svg",
                 "dynamics.png", "dynamics.svg"):  # fmt: skip
        assert (out / name).stat().st_size > 0, name
    cells = pd.read_csv(out / "cells.csv")
    assert len(cells) == 60 and set(cells["n_seeds"]) == {2}
    assert cells.groupby("condition").size().eq(6).all()
    report = (out / "report.md").read_text()
    assert "![" in report and "results.png" in report and "dynamics.png" in report
    # each per-level table has one row per condition, in the grid's order, filled
    per_level = report.split("## Per level")[1].split("## Limits")[0]
    crashes = per_level.split("**crashes**")[1].split("\n\n")[1].splitlines()[2:]
    conditions = list(dict.fromkeys(cells.sort_values("condition_index")["condition"]))
    assert [row.split(" | ")[0].strip("| ") for row in crashes] == conditions
    assert all("–" not in row for row in crashes)
    assert [c["id"] for c in doc["claims"]] == [1, 2, 3, 4, 5, 6, 7]
    for c in doc["claims"]:
        assert c["verdict"].split()[0] in {"holds", "does", "partly", "not"}, c
        assert f"| {c['id']} | {c['claim']} | **{c['verdict']}** |" in report
    from soclab.data import read

    sessions = read.sessions(db)
    summ = sessions[sessions["summaries_only"]]
    assert len(summ) == 10
    runs = read.runs(db)
    bulk = runs[runs["session_id"].isin(summ["id"])]
    assert len(bulk) == 120
    assert {"crashes", "strategy_changes", "ll_soc_before"} <= set(bulk.iloc[0]["summary"])
    # the example runs are stored in full, and their measures agree with the grid's run
    ex_ids = list(doc["database"]["example_run_ids"].values())
    frames = read.frames(ex_ids[0], db=db)
    assert len(frames) > 1000 and len(read.model_frames(ex_ids[0], db=db)) == len(frames)


def test_same_seeds_same_results_whatever_the_workers():
    conds = paper.paper_conditions(ks=(0.5,), thresholds=(0.3, 0.7))
    kw = {"conditions": conds, "levels": ["c_cone_stochastic"], "progress": False}
    one = paper.run_grid(3, master_seed=5, workers=1, **kw)
    two = paper.run_grid(3, master_seed=5, workers=2, **kw)
    pd.testing.assert_frame_equal(one, two)
    other = paper.run_grid(3, master_seed=6, workers=1, **kw)
    assert not set(other["seed"]) & set(one["seed"])
    # common random numbers: every condition meets the same seeds
    assert one.groupby("condition")["seed"].apply(tuple).nunique() == 1
    assert one["mean_ll_soc"].to_numpy().tolist() != other["mean_ll_soc"].to_numpy().tolist()


def test_example_run_is_the_grid_run_and_scored_by_the_shared_measure():
    (ex,) = paper.simulate_examples(master_seed=9, examples=[("a", "b", 0.5, 0.5, 1)])
    grid = paper.run_grid(
        2,
        master_seed=9,
        workers=1,
        conditions=paper.paper_conditions(ks=(0.5,), thresholds=(0.5,)),
        levels=["a_cone_marked_light", "b_obstacles_left_center"],
        progress=False,
    )
    row = grid[(grid["level_id"] == "b_obstacles_left_center") & (grid["seed_index"] == 1)]
    row = row[row["variant"] == "full"].iloc[0]
    assert row["seed"] == ex.seed
    n = int(ex.result.ticks[0])
    changes = strategy_changes(ex.result.traces["input"][:n, 0])
    assert row["strategy_changes"] == changes.size == ex.change_times.size >= 1
    assert row["mean_ll_soc"] == pytest.approx(float(ex.result.mean_ll_soc[0]))


# --------------------------------------------------------------- claim rules
def synthetic_runs(
    changes_by_t: dict[float, float], crashes_by_k: dict[float, float], seed: int = 0
) -> pd.DataFrame:
    """A fake grid with chosen effects: changes grow with threshold, crashes depend on K."""
    rng = np.random.default_rng(seed)
    rows = []
    for ci, cond in enumerate(paper.paper_conditions()):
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


def test_wilcoxon_handles_ties_and_no_difference():
    same = paper_stats.wilcoxon([1, 2, 3], [1, 2, 3])
    assert same["p"] == 1.0 and same["n_nonzero"] == 0
    res = paper_stats.wilcoxon(np.arange(10) + 1.0, np.zeros(10))
    assert res["p"] < 0.01 and res["frac_a_gt_b"] == 1.0
    nan = paper_stats.wilcoxon([1.0, np.nan, 3.0], [0.0, 1.0, np.nan])
    assert nan["n"] == 1


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    "args, expect",
    [
        (["--seeds", "0"], "--seeds"),
        (["--workers", "x"], "--workers"),
        (["--seed", "-1"], "--seed"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(tmp_path, args, expect):
    proc = soclab("paper", *args, "--out", str(tmp_path / "o"), cwd=tmp_path)
    assert proc.returncode == 2 and expect in proc.stderr and "Traceback" not in proc.stderr


def test_out_that_is_a_file_is_bad_input(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    db = f"sqlite:///{tmp_path / 'x.sqlite'}"
    proc = soclab("--db", db, "paper", "--seeds", "1", "--out", str(f), cwd=tmp_path)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "--out" in lines[0]
