"""Input and output of the per-participant fit: a participant's data in, ``fit`` rows out.

**Data.** Per level, the participant's crash count and strategy-change count of each
completed run (the shared measures of :mod:`analysis.measures`, computed from the
recorded input exactly as for the model), and the drift excursion of the same runs.
Runs of the practice level and of levels that are not bundled, or whose content hash
differs from the bundled level, are left out (and listed).

**Results** go to the ``fit`` table, one row for the full model and one for the
baseline (docs/design.md §6), and to ``--json``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from soclab.analysis.fit_bank import (
    BASELINE,
    DRIFT_SD_FLOOR,
    DRIFT_STAT,
    LATTICE,
    METHOD,
    STATS,
    Observed,
    SimBank,
    _zone_mean,
)
from soclab.analysis.fit_optimise import FitResult, FitSettings, fit_observed
from soclab.common.errors import BadInput


def observed_from_db(participant: str, db: Any = None) -> Observed:
    """A participant's per-level counts from the database (see the module docstring)."""
    from soclab.analysis import measures
    from soclab.data import read
    from soclab.data.recorder import validate_participant_code
    from soclab.levels.registry import PRACTICE_LEVEL, bundled_levels, resolve_id

    code = validate_participant_code(participant)
    sess = read.sessions(db)
    mine = sess[sess["participant_code"] == code] if len(sess) else sess
    if mine.empty:
        raise BadInput(f"participant {code!r} has no sessions in the database")
    runs = read.runs(db, session_id=[int(i) for i in mine["id"]])
    runs = runs[runs["status"] == "completed"]
    counts: dict[str, list[np.ndarray]] = {}
    drift: dict[str, list[float]] = {}
    used, skipped = [], []
    levels = bundled_levels()
    fr_all = read.frames([int(r) for r in runs["id"]], db) if len(runs) else None
    for _, run in runs.iterrows():
        rid = int(run["id"])
        lid = resolve_id(str(run["level_id"]))
        if lid is None or lid == PRACTICE_LEVEL:
            skipped.append(
                f"run {rid}: level {run['level_id']} is {'practice' if lid else 'not bundled'}"
            )
            continue
        if levels[lid].content_hash != run["level_hash"]:
            skipped.append(f"run {rid}: level {lid} was changed since it was played (hash differs)")
            continue
        fr = fr_all[fr_all["run_id"] == rid]
        if fr.empty:
            skipped.append(f"run {rid}: no frames")
            continue
        m = measures.run_measures(fr)
        counts.setdefault(lid, []).append(
            np.array([m["crashes"], m["strategy_changes"]], dtype=np.int64)
        )
        dr = measures.drift_response_frames(fr, levels[lid])
        drift.setdefault(lid, []).append(float(_zone_mean(dr[None, :])[0]))
        used.append(rid)
    order = [lv for lv in levels if lv in counts]
    return Observed(
        participant=code,
        counts={lv: np.stack(counts[lv]) for lv in order},
        run_ids=used,
        skipped=skipped,
        drift={lv: np.array(drift[lv], dtype=float) for lv in order},
    )


def fit_participant(
    participant: str,
    db: Any = None,
    settings: FitSettings | None = None,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    record: bool = True,
) -> dict[str, Any]:
    """Fit one participant from the database; store both models in the ``fit`` table."""
    from soclab.analysis.scaleout import TaskRunner

    s = (settings or FitSettings()).validated()
    observed = observed_from_db(participant, db)
    if not observed.counts:
        raise BadInput(
            f"participant {participant!r}: no completed runs of bundled levels to fit"
            + (f" ({'; '.join(observed.skipped)})" if observed.skipped else "")
        )
    with TaskRunner(scheduler, workers) as runner:
        bank = SimBank(observed.level_ids, s.sim_reps, s.seed, runner)
        result = fit_observed(observed, bank, s)
        backend = runner.backend
    doc = result.as_dict()
    doc["backend"] = backend
    doc["method"] = METHOD
    if record:
        doc["fit_ids"] = record_fit_result(result, db)
    from soclab.data.provenance import software_version

    doc["software_version"] = software_version()
    return doc


def record_fit_result(result: FitResult, db: Any = None) -> dict[str, int]:
    """Store the full-model fit and the baseline's score as two ``fit`` rows."""
    from soclab.data.recorder import Recorder

    drift_used = result.settings.get("stats") == "counts+drift"
    config = {
        "settings": result.settings,
        "levels": result.level_ids,
        "stats": list(STATS) + ([DRIFT_STAT] if drift_used else []),
        "likelihood": "negative binomial by moments, var >= mean, mean >= 0.5/R"
        + (
            f"; drift excursion: normal by moments, SD >= {DRIFT_SD_FLOOR} px" if drift_used else ""
        ),
        "lattice": LATTICE,
    }
    with Recorder(db) as rec:
        full_id = rec.record_fit(
            result.participant,
            "full",
            METHOD,
            params={"k": result.k, "threshold": result.threshold},
            uncertainty=result.uncertainty | {"starts": result.starts},
            objective=-result.loglik,
            loglik=result.loglik,
            aic=result.aic,
            bic=result.bic,
            n_simulations=result.n_simulated_runs,
            run_ids=result.run_ids,
            config=config,
        )
        base_id = rec.record_fit(
            result.participant,
            BASELINE,
            METHOD,
            params={"k": "dynamic", "threshold": None},
            uncertainty=None,
            objective=-result.baseline_loglik,
            loglik=result.baseline_loglik,
            aic=result.baseline_aic,
            bic=result.baseline_bic,
            n_simulations=result.settings["sim_reps"] * len(result.level_ids),
            run_ids=result.run_ids,
            config=config,
        )
    return {"full": full_id, "baseline": base_id}
