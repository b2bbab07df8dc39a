"""Statistics for recorded data (docs/design.md §7): crashes by level × agent kind, ratings vs model SoC.

Two analyses, each written as tables (CSV and markdown) and a plot into the report
directory, with a ``report.json`` that says what was estimated and what was not:

1. **Crashes by level × agent kind.** Unit: one completed run (practice and shadow
   replays excluded — a shadow run repeats a human trajectory). Agent kind is the
   participant kind. Only people (``human``) are analysed unless asked otherwise:
   ``--include model`` adds the model's runs for the human-vs-model comparison,
   ``--include bot`` the app's scripted player (rehearsal data). Model: Poisson GLM, log link,
   ``crashes ~ C(level) * C(kind)`` (main effects only when one factor has a single
   level). Crash counts are repeated within participants, so when there are at least
   3 participants a Poisson **GEE** grouped by participant (exchangeable working
   correlation, robust SEs) is fitted too, and its SEs should be preferred. A
   negative-binomial GLM is not fitted by default: its dispersion cannot be estimated
   from mostly-zero model crash counts, which is exactly the usual data here.
2. **Probe ratings against model SoC.** For every shadow replay (``soclab replay
   --shadow``) the participant's rating at a probe is paired with the model's HL SoC
   (and LL SoC) at the same tick along the same trajectory. Model: linear
   **MixedLM** ``rating ~ hl_soc`` with a random intercept per participant (ratings
   of one person share a personal scale use). With a single participant the random
   effect cannot be estimated and OLS is reported instead, saying so.
3. **End-of-trial ratings of study runs, people next to the model**
   (:mod:`analysis.report.study`): ``rating ~ crash + drift + input_noise + level``
   with a random intercept by participant, fitted per participant kind; a table and a
   figure of the coefficients with 95 % CIs side by side.

Small data are handled by reporting, for each model, why it could not be estimated
(too few rows, no variation in the outcome, a singular design, non-convergence)
instead of failing.
"""

from __future__ import annotations

import json
from collections.abc import Collection
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from soclab.analysis.report.models import crash_models, rating_models
from soclab.common.errors import BadInput


def crash_table(
    db: Any = None,
    participant: str | None = None,
    kinds: tuple[str, ...] = ("human",),
    include_pilot: bool = False,
    sessions: Collection[int] | None = None,
) -> pd.DataFrame:
    """One row per completed non-practice, non-shadow run of ``kinds`` (pilot sessions only
    with ``include_pilot``): participant, kind, level, crashes.

    ``participant``: only that code's runs; ``sessions``: only runs of these session ids.
    """
    from soclab.data import read
    from soclab.levels.registry import PRACTICE_LEVEL

    runs = read.run_summary(db)
    if runs.empty:
        return pd.DataFrame(columns=["run_id", "participant", "kind", "level", "crashes"])
    sess = read.sessions(db)[["id", "config"]].rename(columns={"id": "session_id"})
    runs = runs.merge(sess, on="session_id", how="left")
    shadow = runs["config"].map(lambda c: isinstance(c, dict) and c.get("replay") == "shadow")
    keep = (runs["status"] == "completed") & (runs["level_id"] != PRACTICE_LEVEL) & ~shadow
    keep &= runs["participant_kind"].isin(kinds) & analysed_mode(runs["mode"], include_pilot)
    if participant is not None:
        keep &= runs["participant_code"] == participant
    if sessions is not None:
        keep &= runs["session_id"].isin(list(sessions))
    runs = runs[keep]
    summ = (
        runs["summary.crashes"]
        if "summary.crashes" in runs
        else pd.Series(np.nan, index=runs.index)
    )
    crashes = np.where(runs["n_frames"] > 0, runs["crash_frames"], summ)
    out = pd.DataFrame(
        {
            "run_id": runs["run_id"].to_numpy(),
            "participant": runs["participant_code"].to_numpy(),
            "kind": runs["participant_kind"].to_numpy(),
            "level": runs["level_id"].to_numpy(),
            "crashes": pd.to_numeric(pd.Series(crashes), errors="coerce").to_numpy(),
        }
    ).dropna(subset=["crashes"])
    out["crashes"] = out["crashes"].astype(int)
    return out.reset_index(drop=True)


def analysed_mode(mode: pd.Series, include_pilot: bool) -> pd.Series:
    """True where a session's mode is analysed: pilot sessions only when asked."""
    return mode.astype(str).ne("pilot") | include_pilot


def probe_shadow_table(
    db: Any = None,
    participant: str | None = None,
    kinds: tuple[str, ...] = ("human",),
    shadows: Any = None,
    include_pilot: bool = False,
    sessions: Collection[int] | None = None,
) -> pd.DataFrame:
    """Probe ratings of ``kinds`` paired with shadow-model SoC at the same run and tick.

    Shadow replays are looked for in ``db`` and, when given, in ``shadows`` (the
    simulations' database, where ``replay --shadow`` records by default); there only
    those whose ``source_database`` is ``db`` count, as run ids are per database.
    ``participant`` and ``sessions`` select by the session the rated run belongs to.
    """
    from soclab.data import read

    sess = read.sessions(db)
    if sess.empty:
        return pd.DataFrame()
    runs = read.runs(db)
    probes = read.probes(db=db)
    found = [_shadows_in(sess, runs, probes, None)]
    if shadows is not None:
        s_sess = read.sessions(shadows)
        if len(s_sess):
            found.append(
                _shadows_in(s_sess, read.runs(shadows), read.probes(db=shadows), _shown(db))
            )
    shadow_sessions = pd.concat([f[0] for f in found], ignore_index=True)
    if shadow_sessions.empty:
        return pd.DataFrame()
    s_runs = pd.concat([f[1] for f in found], ignore_index=True)
    s_probes = pd.concat([f[2] for f in found], ignore_index=True)
    analysed = sess[analysed_mode(sess["mode"], include_pilot)]
    kind_of = dict(zip(analysed["id"], analysed["participant_kind"], strict=True))
    code_of = dict(zip(sess["id"], sess["participant_code"], strict=True))
    session_of = dict(zip(runs["id"], runs["session_id"], strict=True))
    rows = []
    for _, s in shadow_sessions.iterrows():
        src = int(s["config"]["source_run_id"])
        source_session = session_of.get(src)
        if kind_of.get(source_session) not in kinds:
            continue
        if participant is not None and code_of.get(source_session) != participant:
            continue
        if sessions is not None and source_session not in sessions:
            continue
        for _, sr in s_runs[s_runs["session_key"] == s["session_key"]].iterrows():
            mp = s_probes[s_probes["run_key"] == sr["run_key"]][
                ["tick", "ll_soc", "hl_soc", "rating"]
            ]
            hp = probes[(probes["run_id"] == src) & (probes["respondent"] == "human")]
            if mp.empty or hp.empty:
                continue
            m = hp.merge(
                mp.rename(columns={"rating": "model_rating"}).drop_duplicates("tick"),
                on="tick",
                suffixes=("", "_m"),
            )
            for _, r in m.iterrows():
                rows.append(
                    {
                        "participant": s["config"].get("source_participant", ""),
                        "source_run_id": src,
                        "shadow_run_id": int(sr["id"]),
                        "shadow_params": f"k={s['model_params'].get('k')},t={s['model_params'].get('threshold')}",
                        "probe": r["probe"],
                        "tick": int(r["tick"]),
                        "scale": r["scale"],
                        "rating": float(r["rating"]),
                        "model_rating": float(r["model_rating"]),
                        "ll_soc": r["ll_soc_m"] if "ll_soc_m" in m else r["ll_soc"],
                        "hl_soc": r["hl_soc_m"] if "hl_soc_m" in m else r["hl_soc"],
                    }
                )
    return pd.DataFrame(rows)


def _shown(db: Any) -> str:
    """How a database is named in a shadow session's ``source_database``."""
    from soclab.data import read
    from soclab.data.db import display_url

    return display_url(read.engine_for(db).url)


def _shadows_in(
    sess: pd.DataFrame, runs: pd.DataFrame, probes: pd.DataFrame, source: str | None
) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Shadow sessions of one database with their runs and probes, keyed apart from
    another database's ids; ``source``: only shadows of runs of that database."""

    def is_shadow(c: Any) -> bool:
        return (
            isinstance(c, dict)
            and c.get("replay") == "shadow"
            and (source is None or c.get("source_database") == source)
        )

    where = "own" if source is None else "sim"
    shadow = sess[sess["config"].map(is_shadow)].copy()
    shadow["session_key"] = [f"{where}:{i}" for i in shadow["id"]]
    runs = runs[runs["session_id"].isin(shadow["id"])].copy()
    runs["session_key"] = [f"{where}:{i}" for i in runs["session_id"]]
    runs["run_key"] = [f"{where}:{i}" for i in runs["id"]]
    probes = probes[probes["run_id"].isin(runs["id"])].copy()
    probes["run_key"] = [f"{where}:{i}" for i in probes["run_id"]]
    return shadow, runs, probes


def _write_table(df: pd.DataFrame, path: Path) -> list[str]:
    df.to_csv(path.with_suffix(".csv"), index=False)
    try:
        md = df.to_markdown(index=False)
    except ImportError:  # tabulate missing: a plain fixed-width table
        md = df.to_string(index=False)
    path.with_suffix(".md").write_text(md + "\n")
    return [str(path.with_suffix(".csv")), str(path.with_suffix(".md"))]


def resolve_scope(
    db: Any, participant: str | None, session: str | int | None, include_pilot: bool = False
) -> tuple[set[int] | None, tuple[str, ...]]:
    """The session ids a report is limited to (None: all) and their participant kinds.

    ``participant``: every session of that code; ``session``: one session, by id or
    uuid (as ``soclab db sessions`` lists them); both: that session, which must be the
    participant's. A code or session nobody has (a typo) is BadInput: an empty report
    with exit status 0 would read as "this person had no crashes". So is a choice of
    pilot sessions only, which are left out unless ``include_pilot``.
    """
    from soclab.data import read
    from soclab.data.store import validate_participant_code

    if participant is None and session is None:
        return None, ()
    sess = read.sessions(db)
    if participant is not None:
        validate_participant_code(participant)
        codes = set(sess["participant_code"]) if len(sess) else set()
        if participant not in codes:
            raise BadInput(
                f"--participant {participant!r}: no session with this code in the database "
                f"({len(codes)} participant code(s) recorded)"
            )
        sess = sess[sess["participant_code"] == participant]
    if session is not None:
        key = str(session).strip()
        chosen = sess[sess["id"] == int(key)] if key.isdigit() else sess[sess["uuid"] == key]
        if chosen.empty:
            whose = f" of {participant}" if participant is not None else ""
            raise BadInput(
                f"--session {key!r}: no session{whose} with this id or uuid "
                "(soclab db sessions lists them)"
            )
        sess = chosen
    if not include_pilot and (sess["mode"] == "pilot").all():
        what = f"--session {session}" if session is not None else f"--participant {participant}"
        raise BadInput(
            f"{what}: only pilot sessions (play --pilot), which analyses leave out; "
            "add --include-pilot to report them"
        )
    return {int(i) for i in sess["id"]}, tuple(dict.fromkeys(sess["participant_kind"]))


def _study_ratings(
    db: Any,
    participant: str | None,
    kinds,
    out: Path,
    doc: dict,
    include_pilot: bool = False,
    sessions: Collection[int] | None = None,
) -> list[str]:
    """Analysis 3: end-of-trial ratings of study runs, people next to the model."""
    from soclab.analysis.report import study as report_study

    tab = report_study.study_rating_table(db, participant, kinds, include_pilot, sessions)
    res = report_study.side_by_side(tab, kinds)
    files: list[str] = []
    if len(tab):
        tab.to_csv(out / "study_ratings.csv", index=False)
        files.append(str(out / "study_ratings.csv"))
    wide, long = report_study.table_frames(res)
    files += _write_table(wide, out / "study_ratings_side_by_side")
    long.to_csv(out / "study_ratings_coefficients.csv", index=False)
    files.append(str(out / "study_ratings_coefficients.csv"))
    png = out / "study_ratings_side_by_side.png"
    res["figure"] = str(png) if report_study.figure(res, png) else None
    if res["figure"] is None:
        res["figure_why"] = "no kind's model could be estimated"
    else:
        files.append(str(png))
    doc["study_ratings"] = res
    return files


def build_report(
    db: Any = None,
    out_dir: str | Path = "report",
    participant: str | None = None,
    include: tuple[str, ...] | list[str] | None = None,
    shadows: Any = None,
    include_pilot: bool = False,
    session: str | int | None = None,
) -> dict[str, Any]:
    """Tables, models and plots into ``out_dir``; returns the ``report.json`` document.

    Pilot sessions (``session.mode = pilot``) are left out unless ``include_pilot``.

    ``include``: participant kinds analysed besides ``human`` (``bot``, ``model``).
    ``shadows``: the simulations' database, where shadow replays of ``db``'s runs
    may be recorded (:func:`probe_shadow_table`).
    ``participant`` (a code) and ``session`` (an id or uuid) limit every table and
    figure to that participant's or that session's runs; the participant's own kind
    is then analysed whatever ``include`` says (naming a bot is asking for it).
    """
    from soclab.data import read

    kinds = read.analysed_kinds(include)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # before anything is written
    sessions, scoped_kinds = resolve_scope(db, participant, session, include_pilot)
    kinds = tuple(dict.fromkeys([*kinds, *scoped_kinds]))
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BadInput(f"--out {out}: cannot create the directory: {exc}") from None
    files: list[str] = []
    crashes = crash_table(db, participant, kinds, include_pilot, sessions)
    doc: dict[str, Any] = {
        "participant": participant,
        "sessions": sorted(sessions) if sessions is not None else None,
        "kinds": list(kinds),
        "include_pilot": include_pilot,
        "out": str(out),
    }
    whose = _whose(participant, sessions)
    if len(crashes):
        desc = (
            crashes.groupby(["level", "kind"])["crashes"]
            .agg(runs="size", mean="mean", sd="std", total="sum")
            .reset_index()
        )
        files += _write_table(desc, out / "crashes_by_level_kind")
        fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
        piv = desc.pivot(index="level", columns="kind", values="mean")
        piv.plot.bar(ax=ax)
        ax.set_ylabel("mean crashes per run")
        ax.set_title("Crashes by level and agent kind" + whose)
        fig.savefig(out / "crashes_by_level_kind.png", dpi=100)
        plt.close(fig)
        files.append(str(out / "crashes_by_level_kind.png"))
    doc["crashes"] = crash_models(crashes)
    pairs = probe_shadow_table(db, participant, kinds, shadows, include_pilot, sessions)
    if len(pairs):
        files += _write_table(pairs, out / "ratings_vs_shadow_soc")
        fig, ax = plt.subplots(figsize=(5, 4), constrained_layout=True)
        for name, g in pairs.groupby("participant"):
            ax.scatter(g["hl_soc"], g["rating"], label=str(name), s=16)
        ax.set_xlabel("shadow model HL SoC at the probe")
        ax.set_ylabel("participant rating")
        if whose:
            ax.set_title(whose.strip(" ()"), fontsize=9)
        ax.legend(fontsize=7)
        fig.savefig(out / "ratings_vs_shadow_soc.png", dpi=100)
        plt.close(fig)
        files.append(str(out / "ratings_vs_shadow_soc.png"))
    doc["ratings"] = rating_models(pairs)
    files += _study_ratings(db, participant, kinds, out, doc, include_pilot, sessions)
    doc["files"] = files
    (out / "report.json").write_text(json.dumps(doc, indent=2, default=str))
    doc["files"].append(str(out / "report.json"))
    return doc


def _whose(participant: str | None, sessions: set[int] | None) -> str:
    """`` (P001)``, `` (session 3)`` or `` (P001, session 3)`` for a scoped figure's title."""
    parts = [participant] if participant is not None else []
    if sessions is not None and (participant is None or len(sessions) == 1):
        parts.append(
            f"session{'s' if len(sessions) > 1 else ''} {', '.join(map(str, sorted(sessions)))}"
        )
    return f" ({', '.join(parts)})" if parts else ""
