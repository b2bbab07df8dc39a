"""Fit many participants of a database with one simulation bank (``soclab fit --all``).

Every participant is fitted as ``soclab fit CODE`` fits one (analysis/fit/io.py), one
after the other on one task runner, and the bank store is shared: the first
participant of a protocol simulates its points, the next ones read them and simulate
only the lattice points their own search adds. The result is one table, a row per
participant: code, runs, K and threshold (best lattice point, posterior mean, SD and
95 % interval), log-likelihood, AIC and BIC of the full model and the baseline, the
model preferred by AIC, and flags (parameters the data do not identify,
analysis/fit/identify.py; skipped runs; a participant that could not be fitted).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from soclab.analysis.fit.optimise import FitSettings
from soclab.common.errors import BadInput

#: The table's columns, in order.
COLUMNS: tuple[str, ...] = (
    "code",
    "runs",
    "levels",
    "k",
    "k_mean",
    "k_sd",
    "k_lo95",
    "k_hi95",
    "threshold",
    "threshold_mean",
    "threshold_sd",
    "threshold_lo95",
    "threshold_hi95",
    "loglik",
    "aic",
    "bic",
    "baseline_aic",
    "baseline_bic",
    "delta_aic",
    "preferred",
    "flags",
)


def human_codes(db: Any = None) -> list[str]:
    """Codes of the database's human participants that have a session, in code order."""
    from soclab.data import read

    sess = read.sessions(db)
    if sess.empty:
        return []
    return sorted(set(sess.loc[sess["participant_kind"] == "human", "participant_code"]))


def table_row(doc: dict[str, Any]) -> dict[str, Any]:
    """One participant's row of the table from its fit document."""
    u = doc["uncertainty"]
    flags = [
        f"{'K' if n == 'k' else n} not identified" for n in doc["identifiability"]["not_identified"]
    ]
    if doc["skipped"]:
        flags.append(f"{len(doc['skipped'])} runs skipped")
    row: dict[str, Any] = {
        "code": doc["participant"],
        "runs": len(doc["run_ids"]),
        "levels": len(doc["level_ids"]),
    }
    for name in ("k", "threshold"):
        row[name] = doc[name]
        row[f"{name}_mean"] = u[name]["posterior_mean"]
        row[f"{name}_sd"] = u[name]["sd"]
        row[f"{name}_lo95"], row[f"{name}_hi95"] = u[name]["ci95"]
    row |= {
        "loglik": doc["loglik"],
        "aic": doc["aic"],
        "bic": doc["bic"],
        "baseline_aic": doc["baseline_aic"],
        "baseline_bic": doc["baseline_bic"],
        "delta_aic": doc["delta_aic_full_minus_baseline"],
        "preferred": doc["preferred_by_aic"],
        "flags": "; ".join(flags),
    }
    return row


def failed_row(code: str, reason: str) -> dict[str, Any]:
    """The row of a participant that could not be fitted: the code and why."""
    return {c: None for c in COLUMNS} | {"code": code, "flags": f"not fitted: {reason}"}


def fit_many(
    codes: Sequence[str],
    db: Any = None,
    settings: FitSettings | None = None,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    record: bool = True,
    store: Any = None,
    progress: bool = False,
    precompute: bool = False,
    include_pilot: bool = False,
) -> dict[str, Any]:
    """Fit ``codes`` one after the other with one bank store; the table and every fit.

    Pilot sessions are left out unless ``include_pilot``.
    A participant without usable runs gets a row that says so (``not fitted: …``);
    the others are fitted and, with ``record``, stored as ``soclab fit`` stores them.
    ``precompute``: the whole lattice of each participant's levels is simulated before
    their fit where the store lacks it (analysis/fit/io.py :func:`fit_with_bank`).
    """
    import time

    from soclab.analysis.fit.bank_store import BankStore
    from soclab.analysis.fit.io import fit_with_bank, record_fit_result, result_doc, usable_observed
    from soclab.analysis.scaleout import TaskRunner
    from soclab.common import progress as bars

    s = (settings or FitSettings()).validated()
    store = store if store is not None else BankStore(None)
    t0 = time.perf_counter()
    rows, fits = [], []
    simulated = 0
    with (
        TaskRunner(scheduler, workers) as runner,
        bars.bar(progress, total=len(codes), desc="fit participants", unit="participant") as bar,
    ):
        for code in codes:
            bar.set_postfix_str(code)
            try:
                observed = usable_observed(code, db, include_pilot)
            except BadInput as exc:
                rows.append(failed_row(code, str(exc)))
                bar.update(1)
                continue
            result, bank = fit_with_bank(observed, s, runner, store, precompute)
            doc = result_doc(result, observed, bank, runner.backend, store)
            if record:
                doc["fit_ids"] = record_fit_result(result, db)
            simulated += bank.n_simulated_runs
            fits.append(doc)
            rows.append(table_row(doc))
            bar.update(1)
    return {
        "participants": len(codes),
        "fitted": len(fits),
        "columns": list(COLUMNS),
        "table": rows,
        "fits": fits,
        "simulated_runs": simulated,
        "seconds": round(time.perf_counter() - t0, 2),
        "bank_dir": str(store.root) if store.root is not None else None,
    }
