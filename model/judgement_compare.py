"""Compare the judgement forms on the model itself (model/NOTES.md, "Retrospective judgement").

Runs the model on the bundled factorial study for several simulated participants,
computes each form's end-of-trial judgement (the period is the whole trial, as the
study's one rating after each trial asks), and reports how well each form separates
trials with a crash from those without, drift on from off (level b has no drift zone
and is left out of that contrast), and strong or weak input noise from none::

    python -m soclab.model.judgement_compare --participants 8 --k 0.5 --threshold 0.5

Separation is Cohen's d (pooled SD) and the mean difference in SoC units.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
from soclab.levels.study import expand, load_study
from soclab.model.judgement import FORMS, judge
from soclab.model.params import ModelParams
from soclab.model.study_run import TrialRun, simulate_trials

CONTRASTS = ("crash", "drift", "noise_strong", "noise_weak")


def trial_traces(run: TrialRun) -> dict[str, np.ndarray]:
    """One run's LL/HL SoC, crash and strategy-change masks (index = tick - 1)."""
    r, i = run.result, run.i
    n = int(r.traces["active"][:, i].sum())
    switch = np.zeros(n, dtype=bool)
    for ev in r.selections[i][1:]:  # the first selection sets a strategy, it changes none
        if 0 < ev["tick"] <= n:
            switch[ev["tick"] - 1] = True
    return {
        "ll": r.traces["ll_soc"][:n, i],
        "hl": r.traces["hl_soc"][:n, i],
        "crash": r.frames["crash"][:n, i].astype(bool),
        "switch": switch,
    }


def end_of_trial_judgements(
    runs: list[TrialRun], momentary_params: dict | None = None
) -> dict[str, np.ndarray]:
    """Each form's judgement of each whole trial (padded to one (N, T) batch)."""
    traces = [trial_traces(r) for r in runs]
    t_max = max(len(t["ll"]) for t in traces)
    arr = {
        k: np.stack(
            [np.pad(t[k], (0, t_max - len(t[k])), constant_values=t[k][-1]) for t in traces]
        )
        for k in ("ll", "hl", "crash", "switch")
    }
    start = np.zeros(len(runs), dtype=np.int64)
    end = np.array([len(t["ll"]) for t in traces])
    return {
        form: judge(
            arr["ll"],
            arr["hl"],
            arr["crash"],
            arr["switch"],
            start,
            end,
            form=form,
            momentary_params=momentary_params,
        )
        for form in FORMS
    }


def cohens_d(a: np.ndarray, b: np.ndarray) -> float:
    """(mean a - mean b) / pooled SD; NaN when a group is too small."""
    if len(a) < 2 or len(b) < 2:
        return float("nan")
    pooled = np.sqrt(
        ((len(a) - 1) * a.var(ddof=1) + (len(b) - 1) * b.var(ddof=1)) / (len(a) + len(b) - 2)
    )
    return float((a.mean() - b.mean()) / pooled) if pooled > 0 else float("nan")


def contrast_masks(runs: list[TrialRun]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per contrast, (condition trials, reference trials) masks."""
    crash = np.array([r.result.crashes[r.i] > 0 for r in runs])
    drift = np.array([r.trial.conditions["drift"] for r in runs])
    noise = np.array([r.trial.conditions["input_noise"] for r in runs])
    has_zone = np.array([r.trial.base_level != "b_obstacles_left_center" for r in runs])
    return {
        "crash": (crash, ~crash),
        "drift": ((drift == "on") & has_zone, (drift == "off") & has_zone),
        "noise_strong": (noise == "strong", noise == "none"),
        "noise_weak": (noise == "weak", noise == "none"),
    }


#: Momentary experience from the SoC alone: crashes and strategy changes leave no mark.
NO_EVENTS = {"crash_level": 1.0, "switch_drop": 0.0}


def compare(
    participants: int = 8, k: float = 0.5, threshold: float = 0.5, events: bool = True
) -> dict[str, Any]:
    """Run the factorial study and score every form on every contrast.

    ``events=False`` judges the LL/HL SoC alone (:data:`NO_EVENTS`), to show how much
    of a separation the model's SoC carries without the event terms.
    """
    study = load_study("factorial")
    trials = [t for p in range(1, participants + 1) for t in expand(study, f"P{p:03d}")]
    runs = simulate_trials(
        trials,
        ModelParams.full(k=k, threshold=threshold),
        record_internals=True,
        record_frames=True,
    )
    judged = end_of_trial_judgements(runs, None if events else NO_EVENTS)
    masks = contrast_masks(runs)
    table: dict[str, dict[str, dict[str, float]]] = {}
    for form, j in judged.items():
        table[form] = {}
        for name, (a, b) in masks.items():
            table[form][name] = {
                "d": cohens_d(j[a], j[b]),
                "diff": float(j[a].mean() - j[b].mean()) if a.any() and b.any() else float("nan"),
            }
    return {
        "participants": participants,
        "trials": len(runs),
        "crash_trials": int(masks["crash"][0].sum()),
        "params": {"k": k, "threshold": threshold},
        "events": events,
        "table": table,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--participants", type=int, default=8)
    p.add_argument("--k", type=float, default=0.5)
    p.add_argument("--threshold", type=float, default=0.5)
    p.add_argument("--no-events", action="store_true", help="judge the LL/HL SoC alone")
    args = p.parse_args(argv)
    doc = compare(args.participants, args.k, args.threshold, events=not args.no_events)
    print(
        f"{doc['trials']} trials ({doc['participants']} participants), "
        f"{doc['crash_trials']} with a crash; K={args.k} threshold={args.threshold}"
        + ("" if doc["events"] else "; SoC alone, no event terms")
    )
    print(f"{'form':<10}" + "".join(f"{c:>24}" for c in CONTRASTS))
    for form, row in doc["table"].items():
        cells = "".join(f"{row[c]['d']:>+12.2f} ({row[c]['diff']:+.3f})" for c in CONTRASTS)
        print(f"{form:<10}{cells}")
    print("cells: Cohen's d (mean difference in SoC units); condition minus reference")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
