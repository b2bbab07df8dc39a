"""Input and output of the per-participant fit: a participant's data in, ``fit`` rows out.

**Data.** Per level, the participant's crash count and strategy-change count of each
completed run (the shared measures of :mod:`analysis.measures`, computed from the
recorded input exactly as for the model), the drift excursion of the same runs, and
their 1-7 probe ratings by level probe. A level is a bundled level, or a level whose
text the session stored (``config["level_files"]``: a study's trial levels, with ids
``<base>-<hash8>``); its content hash must match the run's, and the fit's simulation
bank simulates that very level. Runs of the practice level and of levels that match
neither are left out (and listed).

**Results** go to the ``fit`` table, one row for the full model and one for the
baseline (docs/design.md §6), and to ``--json``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from soclab.analysis.fit.bank import (
    BASELINE,
    DRIFT_SD_FLOOR,
    DRIFT_STAT,
    LATTICE,
    METHOD,
    Observed,
    SimBank,
    allocate_reps,
)
from soclab.analysis.fit.optimise import FitResult, FitSettings, fit_observed
from soclab.analysis.fit.run_stats import STATS, zone_mean
from soclab.common.errors import BadInput


def _stored_level(run: Any, configs: dict[int, dict], cache: dict) -> tuple[Any, str] | None:
    """A study trial's level from the text its session stored (``level_files``), or None."""
    import tomllib

    from soclab.levels.format import parse_level

    text = (configs.get(int(run["session_id"])) or {}).get("level_files", {}).get(run["level_id"])
    if not isinstance(text, str):
        return None
    if text not in cache:
        try:
            cache[text] = parse_level(tomllib.loads(text), f"level {run['level_id']} (stored)")
        except (tomllib.TOMLDecodeError, BadInput):
            cache[text] = None
    return None if cache[text] is None else (cache[text], text)


def observed_from_db(participant: str, db: Any = None, include_pilot: bool = False) -> Observed:
    """A participant's per-level counts and ratings from the database (module docstring);
    pilot sessions (``session.mode = pilot``) only with ``include_pilot``."""
    from soclab.analysis.drift_response import drift_response_frames
    from soclab.analysis.measures_runs import run_measures
    from soclab.data import read
    from soclab.data.store import validate_participant_code
    from soclab.levels.registry import PRACTICE_LEVEL, bundled_levels, resolve_id

    code = validate_participant_code(participant)
    sess = read.sessions(db)
    mine = sess[sess["participant_code"] == code] if len(sess) else sess
    if mine.empty:
        raise BadInput(f"participant {code!r} has no sessions in the database")
    if not include_pilot:
        mine = mine[mine["mode"] != "pilot"]
        if mine.empty:
            raise BadInput(
                f"participant {code!r} has only pilot sessions, which are not fitted "
                "unless --include-pilot"
            )
    configs = {int(r["id"]): r["config"] or {} for _, r in mine.iterrows()}
    runs = read.runs(db, session_id=[int(i) for i in mine["id"]])
    runs = runs[runs["status"] == "completed"]
    counts: dict[str, list[np.ndarray]] = {}
    drift: dict[str, list[float]] = {}
    ratings: dict[str, list[np.ndarray]] = {}
    texts: dict[str, str] = {}
    used, skipped = [], []
    levels = bundled_levels()
    stored: dict[str, Any] = {}
    ids = [int(r) for r in runs["id"]]
    fr_all = read.frames(ids, db) if len(runs) else None
    pr_all = read.probes(ids, db) if len(runs) else None
    for _, run in runs.iterrows():
        rid = int(run["id"])
        lid = resolve_id(str(run["level_id"]))
        level = levels.get(lid) if lid is not None else None
        if lid == PRACTICE_LEVEL:
            skipped.append(f"run {rid}: level {run['level_id']} is practice")
            continue
        if level is None or level.content_hash != run["level_hash"]:
            # a study trial's level (derived id) or a changed bundled level: the text the
            # session stored is what was played, if its hash matches
            found = _stored_level(run, configs, stored)
            if found is None or found[0].content_hash != run["level_hash"]:
                why = (
                    "was changed since it was played (hash differs)" if level else "is not bundled"
                )
                skipped.append(f"run {rid}: level {run['level_id']} {why}")
                continue
            level, text = found
            lid = str(run["level_id"])
            texts[lid] = text
        fr = fr_all[fr_all["run_id"] == rid]
        if fr.empty:
            skipped.append(f"run {rid}: no frames")
            continue
        m = run_measures(fr)
        counts.setdefault(lid, []).append(
            np.array([m["crashes"], m["strategy_changes"]], dtype=np.int64)
        )
        dr = drift_response_frames(fr, level)
        drift.setdefault(lid, []).append(float(zone_mean(dr[None, :])[0]))
        ratings.setdefault(lid, []).append(_run_ratings(pr_all[pr_all["run_id"] == rid], level))
        used.append(rid)
    labels = {lv: t for lv, t in trial_labels(configs).items() if lv in counts}
    bases = {lv: b for lv, b in trial_bases(configs).items() if lv in counts}
    order = [lv for lv in levels if lv in counts] + sorted(
        (lv for lv in counts if lv not in levels), key=lambda lv: (labels.get(lv, lv), lv)
    )
    return Observed(
        participant=code,
        counts={lv: np.stack(counts[lv]) for lv in order},
        run_ids=used,
        skipped=skipped,
        drift={lv: np.array(drift[lv], dtype=float) for lv in order},
        ratings={lv: np.stack(ratings[lv]) for lv in order},
        level_texts=texts,
        labels=labels,
        bases=bases,
    )


def trial_bases(configs: dict[int, dict]) -> dict[str, str]:
    """The base level of each study trial level of some sessions, by level id."""
    out: dict[str, str] = {}
    for cfg in configs.values():
        for t in (cfg.get("study") or {}).get("trials") or []:
            if isinstance(t, dict) and "level_id" in t:
                out[str(t["level_id"])] = str(t.get("base_level", t["level_id"]))
    return out


def trial_labels(configs: dict[int, dict]) -> dict[str, str]:
    """Readable names of the study trial levels of some sessions, by level id.

    ``base · factor=value · …`` from the trials each study session stored; cells that
    play the very same level (e.g. drift off on a level without drift) share a level
    and list every value in the study file's order (``drift=on|off``). Two levels with one name (a study file
    changed between sessions) get their id's hash suffix.
    """
    cells: dict[str, list[tuple[tuple[int, int], str, dict]]] = {}
    for cfg in configs.values():
        for t in (cfg.get("study") or {}).get("trials") or []:
            if isinstance(t, dict) and "level_id" in t:
                where = (int(t.get("block_index", 0)), int(t.get("cell", 0)))
                cond = dict(t.get("conditions") or {})
                base = str(t.get("base_level", t["level_id"]))
                cells.setdefault(str(t["level_id"]), []).append((where, base, cond))
    out: dict[str, str] = {}
    for lid, found in cells.items():
        cs = [(base, cond) for _, base, cond in sorted(found, key=lambda c: c[0])]  # file order
        factors = list(dict.fromkeys(f for _, c in cs for f in c))
        values = [
            f"{f}={'|'.join(dict.fromkeys(str(c[f]) for _, c in cs if f in c))}" for f in factors
        ]
        out[lid] = " · ".join([cs[0][0], *values])
    names = list(out.values())
    return {lid: f"{t} [{lid[-8:]}]" if names.count(t) > 1 else t for lid, t in out.items()}


def _run_ratings(probes: Any, level: Any) -> np.ndarray:
    """(Q,) 1-7 ratings of one run by the index of the level probe they answered (NaN: none).

    The end-of-trial question the app asks at a time limit has the name of the level's
    end-of-trial probe, so it is matched by name like every other.
    """
    names = [p.name for p in level.probes]
    out = np.full(max(len(names), 1), np.nan)
    for _, p in probes.iterrows():
        if p["scale"] == "1-7" and p["probe"] in names and np.isfinite(p["rating"]):
            out[names.index(p["probe"])] = float(p["rating"])
    return out


def usable_observed(participant: str, db: Any = None, include_pilot: bool = False) -> Observed:
    """:func:`observed_from_db`, or BadInput when nothing of it can be fitted."""
    observed = observed_from_db(participant, db, include_pilot)
    if not observed.counts:
        raise BadInput(
            f"participant {participant!r}: no completed runs of known levels to fit"
            + (f" ({'; '.join(observed.skipped)})" if observed.skipped else "")
        )
    return observed


def open_bank(observed: Observed, s: FitSettings, runner: Any, store: Any) -> SimBank:
    """The simulation bank of one participant's levels, read from ``store`` where it has them.

    Each base level gets ``s.sim_reps`` runs per candidate, shared by its trial levels
    in proportion to the participant's runs (:func:`analysis.fit.bank.allocate_reps`).
    """
    return SimBank(
        observed.level_ids,
        s.sim_reps,
        s.seed,
        runner,
        level_texts=observed.level_texts,
        store=store,
        level_reps=allocate_reps(observed.runs, observed.bases, s.sim_reps),
        bases=observed.bases,
    )


def fit_with_bank(
    observed: Observed, s: FitSettings, runner: Any, store: Any, precompute: bool = False
) -> tuple[FitResult, SimBank]:
    """Fit one participant; the points simulated for it go to ``store`` (also when stopped).

    ``precompute``: first simulate every lattice point the store lacks (one large batch
    per level), after which this and every later fit on these levels is a lookup.
    """
    bank = open_bank(observed, s, runner, store)
    try:
        if precompute:
            bank.precompute_lattice()
            bank.save()
        return fit_observed(observed, bank, s), bank
    finally:
        bank.save()


def result_doc(
    result: FitResult, observed: Observed, bank: SimBank, backend: str, store: Any
) -> dict[str, Any]:
    """The ``--json`` document of one fit: the result, its bank, its identifiability."""
    from soclab.analysis.fit.identify import identifiability
    from soclab.data.provenance import software_version

    doc = result.as_dict()
    doc["backend"] = backend
    doc["method"] = METHOD
    doc["level_names"] = [observed.label(lv) for lv in result.level_ids]
    doc["level_runs"] = [int(observed.counts[lv].shape[0]) for lv in result.level_ids]
    doc["bank"] = {
        "dir": str(store.root) if store is not None and store.root is not None else None,
        "points_read": bank.n_loaded_points,
        "runs_per_candidate": int(bank.rep_counts.sum()),
        "simulated_runs": bank.n_simulated_runs,
        "simulation_seconds": round(bank.sim_seconds, 2),
    }
    doc["identifiability"] = identifiability(result, observed)
    doc["software_version"] = software_version()
    return doc


def fit_participant(
    participant: str,
    db: Any = None,
    settings: FitSettings | None = None,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    record: bool = True,
    include_pilot: bool = False,
    store: Any = None,
    precompute: bool = False,
) -> dict[str, Any]:
    """Fit one participant from the database; store both models in the ``fit`` table.

    Pilot sessions are left out unless ``include_pilot``. ``store``: where the
    simulation bank is kept between fits (:class:`analysis.fit.bank_store.BankStore`;
    ``None``: built afresh, in memory); ``precompute``: see :func:`fit_with_bank`.
    """
    from soclab.analysis.scaleout import TaskRunner

    s = (settings or FitSettings()).validated()
    observed = usable_observed(participant, db, include_pilot)
    with TaskRunner(scheduler, workers) as runner:
        result, bank = fit_with_bank(observed, s, runner, store, precompute)
        backend = runner.backend
    doc = result_doc(result, observed, bank, backend, store)
    if record:
        doc["fit_ids"] = record_fit_result(result, db)
    return doc


def record_fit_result(result: FitResult, db: Any = None) -> dict[str, int]:
    """Store the full-model fit and the baseline's score as two ``fit`` rows."""
    from soclab.data.recorder import Recorder

    drift_used = result.settings.get("stats") == "counts+drift"
    ratings_used = result.ratings is not None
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
    if ratings_used:
        config["stats"] = [*config["stats"], "ratings"]
        config["likelihood"] += (
            "; ratings: peak-end judgement of simulated runs (crash-matched) through the "
            "participant's cumulative-logit mapping, profiled"
        )
        config["without_ratings"] = result.ratings["without_ratings"]
    with Recorder(db) as rec:
        full_id = rec.record_fit(
            result.participant,
            "full",
            METHOD,
            params={"k": result.k, "threshold": result.threshold}
            | ({"ratings": result.ratings["mapping"]} if ratings_used else {}),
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
            params={"k": "dynamic", "threshold": None}
            | ({"ratings": result.ratings["baseline_mapping"]} if ratings_used else {}),
            uncertainty=None,
            objective=-result.baseline_loglik,
            loglik=result.baseline_loglik,
            aic=result.baseline_aic,
            bic=result.baseline_bic,
            n_simulations=result.runs_per_candidate,
            run_ids=result.run_ids,
            config=config,
        )
    return {"full": full_id, "baseline": base_id}
