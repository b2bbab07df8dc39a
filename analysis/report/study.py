"""People's and the model's end-of-trial ratings, side by side (``soclab report``).

The same mixed model is fitted to each participant kind's ratings (docs/design.md §5,
§7)::

    rating ~ crash + drift + input_noise + level,  random intercept by participant

on the end-of-trial ratings (probe :data:`levels.study.END_OF_TRIAL`) of completed
study runs: runs whose summary names a study trial, written by ``soclab play
--study`` and ``soclab simulate --study --db`` alike. ``crash`` is 1 when the trial
had at least one crash; ``drift`` and ``input_noise`` are the trial's stored
conditions (treatment coding against ``off`` and ``none``; a study without that
factor gives the value ``level``: as the level file has it); ``level`` is the base
level, against the first in alphabetical order. The random intercept absorbs each
participant's own use of the scale. A simulated participant of ``simulate --study``
is the study participant it played as, within its parameter set.

Fitted with statsmodels' MixedLM (REML), Wald 95 % CIs. One participant leaves the
random intercept unidentified: OLS is fitted and the report says so. What cannot be
estimated is named with the reason, never dropped silently: a term that does not
vary (no trial had a crash, drift never switched off), a term aliased with others,
too few ratings for the coefficients, constant ratings, no data of a kind.
"""

from __future__ import annotations

import warnings
from collections.abc import Collection
from typing import Any

import numpy as np
import pandas as pd

#: Kinds shown side by side, and their column titles.
KIND_LABELS = {"human": "people", "model": "model", "bot": "bot"}
FORMULA = "rating ~ crash + drift + input_noise + level, random intercept by participant"
#: Reference (first) values of the condition factors; others follow in this order.
FACTOR_ORDER = {"drift": ("off", "on"), "input_noise": ("none", "weak", "strong")}
COLUMNS = [
    "run_id", "kind", "participant", "study", "trial", "level", "drift", "input_noise",
    "crashes", "crash", "rating", "scale",
]  # fmt: skip


def study_rating_table(
    db: Any = None,
    participant: str | None = None,
    kinds: tuple[str, ...] = ("human",),
    include_pilot: bool = False,
    sessions: Collection[int] | None = None,
) -> pd.DataFrame:
    """One row per end-of-trial rating of a completed study run of ``kinds`` (see module);
    runs of pilot sessions only with ``include_pilot``.

    ``participant``: only that code's runs; ``sessions``: only runs of these session ids.
    """
    from soclab.data import read
    from soclab.levels.study import END_OF_TRIAL

    runs = read.run_summary(db)
    if runs.empty or "summary.study.id" not in runs:
        return pd.DataFrame(columns=COLUMNS)
    practice = runs.get("summary.study.practice", pd.Series(False, index=runs.index))
    keep = runs["summary.study.id"].notna() & (runs["status"] == "completed")
    keep &= ~practice.fillna(False).astype(bool) & runs["participant_kind"].isin(kinds)
    keep &= runs["mode"].astype(str).ne("pilot") | include_pilot
    if participant is not None:
        keep &= runs["participant_code"] == participant
    if sessions is not None:
        keep &= runs["session_id"].isin(list(sessions))
    runs = runs[keep]
    probes = read.probes(db=db)
    if runs.empty or probes.empty:
        return pd.DataFrame(columns=COLUMNS)
    probes = probes[(probes["probe"] == END_OF_TRIAL) & probes["run_id"].isin(runs["run_id"])]
    sess = read.sessions(db).set_index("id")
    summ = runs.get("summary.crashes", pd.Series(np.nan, index=runs.index))
    crashes = np.where(runs["n_frames"] > 0, runs["crash_frames"], summ)
    tab = pd.DataFrame(
        {
            "run_id": runs["run_id"].to_numpy(),
            "kind": runs["participant_kind"].to_numpy(),
            "code": runs["participant_code"].to_numpy(),
            "session_id": runs["session_id"].to_numpy(),
            "study": runs["summary.study.id"].to_numpy(),
            "trial": runs["summary.study.trial"].to_numpy(),
            "level": runs["summary.study.base_level"].to_numpy(),
            "crashes": pd.to_numeric(pd.Series(crashes), errors="coerce").to_numpy(),
        }
    )
    for factor in FACTOR_ORDER:
        col = f"summary.study.conditions.{factor}"
        values = runs[col] if col in runs else pd.Series(np.nan, index=runs.index)
        tab[factor] = values.astype(object).fillna("level").astype(str).to_numpy()
    tab["participant"] = [
        _group(code, sess.loc[sid, "config"] if sid in sess.index else None)
        for code, sid in zip(tab["code"], tab["session_id"], strict=True)
    ]
    first = probes.sort_values(["run_id", "tick"]).drop_duplicates("run_id")
    tab = tab.merge(first[["run_id", "rating", "scale"]], on="run_id", how="inner")
    tab = tab.dropna(subset=["crashes", "rating"])
    tab["crash"] = (tab["crashes"] > 0).astype(int)
    return tab[COLUMNS].reset_index(drop=True)


def _group(code: str, config: Any) -> str:
    """The participant of the random intercept: the code, or the study participant a model played."""
    study = config.get("study") if isinstance(config, dict) else None
    played = study.get("participant") if isinstance(study, dict) else None
    return code if played in (None, code) else f"{code}/{played}"


# ------------------------------------------------------------------------ design
def design(tab: pd.DataFrame) -> tuple[pd.DataFrame, dict[str, str]]:
    """The fixed-effects design (named columns) and the terms that cannot be estimated."""
    cols: dict[str, np.ndarray] = {"Intercept": np.ones(len(tab))}
    missing: dict[str, str] = {}
    n_crash = int(tab["crash"].sum())
    if n_crash == 0:
        missing["crash"] = "no trial had a crash"
    elif n_crash == len(tab):
        missing["crash"] = "every trial had a crash"
    else:
        cols["crash"] = tab["crash"].to_numpy(float)
    for factor, order in FACTOR_ORDER.items():
        seen = set(tab[factor])
        present = [v for v in [*order, *sorted(seen - set(order))] if v in seen]
        if len(present) < 2:
            missing[factor] = f"not varied: every trial has {factor}={present[0]}"
            continue
        for v in order:
            if v not in seen:
                missing[f"{factor}[{v}]"] = f"no trial with {factor}={v}"
        for v in present[1:]:  # against the first present value: off / none
            cols[f"{factor}[{v}]"] = (tab[factor] == v).to_numpy(float)
    levels = sorted(set(tab["level"]))
    if len(levels) < 2:
        missing["level"] = f"one level only ({levels[0] if levels else '-'})"
    for lv in levels[1:]:
        cols[f"level[{lv}]"] = (tab["level"] == lv).to_numpy(float)
    x = pd.DataFrame(cols, index=tab.index)
    kept: list[str] = []
    for name in x.columns:  # drop a column that adds nothing to the ones before it
        if np.linalg.matrix_rank(x[[*kept, name]].to_numpy()) > len(kept):
            kept.append(name)
        else:
            missing[name] = "aliased with the other terms in these data (confounded)"
    return x[kept], missing


def fit_kind(tab: pd.DataFrame) -> dict[str, Any]:
    """The mixed model on one kind's ratings, or why it cannot be estimated."""
    import statsmodels.api as sm

    n = len(tab)
    res: dict[str, Any] = {
        "formula": FORMULA,
        "n_ratings": n,
        "n_participants": int(tab["participant"].nunique()),
        "n_trials_with_crash": int(tab["crash"].sum()),
    }
    if n == 0:
        return res | {"estimated": False, "why": "no end-of-trial ratings of study runs"}
    if tab["rating"].nunique() < 2:
        return res | {
            "estimated": False,
            "why": f"every rating is {tab['rating'].iloc[0]:g}: nothing to model",
        }
    x, missing = design(tab)
    res["not_estimable"] = missing
    if n < x.shape[1] + 2:
        return res | {
            "estimated": False,
            "why": f"too few ratings: {n} for {x.shape[1]} coefficients (need at least "
            f"{x.shape[1] + 2})",
        }
    y = tab["rating"].to_numpy(float)
    groups = tab["participant"].to_numpy()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            if res["n_participants"] >= 2:
                fit = sm.MixedLM(y, x, groups=groups).fit(reml=True)
                res["model"] = "mixedlm (REML), random intercept by participant"
                names = list(fit.fe_params.index)
                res["group_var"] = float(np.asarray(fit.cov_re)[0, 0])
                res["converged"] = bool(fit.converged)
            else:
                fit = sm.OLS(y, x).fit()
                res["model"] = "ols (one participant: the random intercept cannot be estimated)"
                names = list(fit.params.index)
        ci = fit.conf_int()
        coef = {
            name: {
                "estimate": float(fit.params[name]),
                "se": float(fit.bse[name]),
                "ci_low": float(ci.loc[name].iloc[0]),
                "ci_high": float(ci.loc[name].iloc[1]),
                "p": float(fit.pvalues[name]),
            }
            for name in names
        }
        if not all(np.isfinite([c["se"] for c in coef.values()])):
            raise ValueError("some standard errors are not finite (a singular fit)")
        res["warnings"] = sorted({str(w.message).splitlines()[0] for w in caught})
        res["notes"] = _fit_notes(res)
        return res | {"estimated": True, "coef": coef}
    except Exception as exc:  # noqa: BLE001 - reported, not raised
        return res | {"estimated": False, "why": f"the fit failed: {str(exc).splitlines()[0]}"}


def _fit_notes(res: dict[str, Any]) -> list[str]:
    """What a reader must know about a fit that did not go cleanly."""
    notes = []
    if res.get("converged") is False:
        notes.append("MixedLM did not converge (statsmodels' warnings are in report.json)")
    if res.get("group_var") is not None and res["group_var"] < 1e-6:
        notes.append(
            "random-intercept variance ~0 (participants do not differ in their level): "
            "the coefficients are those of OLS"
        )
    return notes


def side_by_side(tab: pd.DataFrame, kinds: tuple[str, ...]) -> dict[str, Any]:
    """The model per kind: people, the model (and the bot when analysed), with what is missing."""
    shown = [k for k in KIND_LABELS if k in kinds or k in ("human", "model")]
    by_kind: dict[str, Any] = {}
    for kind in shown:
        if kind not in kinds:
            by_kind[kind] = {"estimated": False, "why": f"not analysed: add --include {kind}"}
            continue
        part = tab[tab["kind"] == kind]
        res = fit_kind(part)
        if not len(part):
            what = "no human data" if kind == "human" else f"no {kind} data"
            res["why"] = f"{what}: no end-of-trial ratings of {kind} study runs"
        by_kind[kind] = res
    scales = sorted(set(tab["scale"])) if len(tab) else []
    return {"formula": FORMULA, "n_ratings": int(len(tab)), "scales": scales, "by_kind": by_kind}


# ----------------------------------------------------------------- table, figure
def terms_of(res: dict[str, Any]) -> list[str]:
    """Every term estimated or named as not estimable, in design order."""
    seen: list[str] = []
    for r in res["by_kind"].values():
        for name in [*r.get("coef", {}), *r.get("not_estimable", {})]:
            if name not in seen:
                seen.append(name)
    rank = {"Intercept": 0, "crash": 1, "drift": 2, "input_noise": 3, "level": 4}

    def key(term: str) -> tuple[int, int, int]:
        head, _, value = term.rstrip("]").partition("[")
        order = FACTOR_ORDER.get(head, ())
        within = order.index(value) if value in order else len(order)
        return rank.get(head, 5), within, seen.index(term)

    return sorted(seen, key=key)


def table_frames(res: dict[str, Any]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(wide table for reading: one column per kind, long table of numbers for CSV)."""
    terms = terms_of(res)
    wide: dict[str, list[str]] = {"term": ["n ratings", "n participants", "model", *terms]}
    long_rows = []
    for kind, r in res["by_kind"].items():
        fitted = bool(r.get("estimated"))
        col = [
            str(r.get("n_ratings", 0)),
            str(r.get("n_participants", 0)),
            "; ".join([r["model"], *r["notes"]]) if fitted else f"not estimated: {r.get('why')}",
        ]
        for t in terms:
            c = r.get("coef", {}).get(t)
            why = r.get("not_estimable", {}).get(t)
            if c is not None:
                col.append(f"{c['estimate']:.3f} [{c['ci_low']:.3f}, {c['ci_high']:.3f}]")
                long_rows.append({"kind": kind, "term": t, **c, "note": ""})
            elif why is not None:
                col.append(f"n/e: {why}")
                long_rows.append({"kind": kind, "term": t, "note": why})
            else:
                col.append("-")
        if not fitted:
            long_rows.append({"kind": kind, "term": "", "note": f"not estimated: {r.get('why')}"})
        wide[f"{KIND_LABELS[kind]} (95% CI)"] = col
    cols = ["kind", "term", "estimate", "se", "ci_low", "ci_high", "p", "note"]
    return pd.DataFrame(wide), pd.DataFrame(long_rows, columns=cols)


def figure(res: dict[str, Any], path) -> bool:
    """Coefficients with 95 % CIs, kinds side by side per term; False when nothing is estimated."""
    import matplotlib.pyplot as plt

    fitted = {k: r for k, r in res["by_kind"].items() if r.get("estimated")}
    if not fitted:
        return False
    terms = [
        t
        for t in terms_of(res)
        if t != "Intercept" and any(t in r["coef"] for r in fitted.values())
    ]
    fig, ax = plt.subplots(figsize=(7, 1.2 + 0.45 * max(len(terms), 1)), constrained_layout=True)
    width = 0.7 / len(fitted)
    for j, (kind, r) in enumerate(fitted.items()):
        ys, est, lo, hi = [], [], [], []
        for i, t in enumerate(terms):
            c = r["coef"].get(t)
            if c is not None:
                ys.append(i - 0.35 + width * (j + 0.5))
                est.append(c["estimate"])
                lo.append(c["estimate"] - c["ci_low"])
                hi.append(c["ci_high"] - c["estimate"])
        ax.errorbar(est, ys, xerr=[lo, hi], fmt="o", capsize=3, label=KIND_LABELS[kind])
    ax.axvline(0.0, color="0.6", lw=0.8)
    ax.set_yticks(range(len(terms)), terms)
    ax.invert_yaxis()
    ax.set_xlabel("effect on the end-of-trial rating (95% CI)")
    ax.legend(fontsize=8)
    notes = [f"{KIND_LABELS[k]}: {r['why']}" for k, r in res["by_kind"].items() if k not in fitted]
    for k, r in fitted.items():
        notes += [f"{KIND_LABELS[k]}, {t}: {why}" for t, why in r["not_estimable"].items()]
    ax.set_title(
        "\n".join(["rating ~ crash + drift + input noise + level, random intercept", *notes]),
        fontsize=8 if notes else 11,
    )
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True
