"""The paper study in the database: one summaries-only model session per condition and
(noise, CCL) setting, and the example runs in full (frames, model frames, events).

:mod:`analysis.paper.run` computes the runs, this module stores them; the stored summaries carry the same measures as
``runs.csv``, plus the noise and CCL settings, so a study can be re-analysed from the
database alone (docs/design.md §6).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import pandas as pd
from soclab.analysis.paper.conditions import Condition, Example
from soclab.analysis.paper.constants import MEASURES, setting_key

if TYPE_CHECKING:
    from soclab.data.database import Database

#: Measures stored as whole numbers.
_COUNTS = {
    "crashes",
    "strategy_changes",
    "strategy_changes_50ms",
    "strategy_selections",
    "monitor_selections",
    "ticks",
}


def _summary(row: pd.Series) -> dict[str, Any]:
    """A run's summary as stored: study, noise and CCL setting, condition, seed index,
    measures."""
    out: dict[str, Any] = {"study": "paper", "noise": row["noise"], "ccl": row["ccl"]}
    out["condition"] = row["condition"]
    out["seed_index"] = int(row["seed_index"])
    for name in (*MEASURES, "ticks"):
        v = float(row[name])
        out[name] = None if math.isnan(v) else (int(v) if name in _COUNTS else v)
    out["strategies"] = row["strategies"].split() if row["strategies"] else []
    return out


def record_grid(
    db: Database | str | None,
    runs: pd.DataFrame,
    conditions: list[Condition],
    *,
    master_seed: int,
    examples: Sequence[Example] = (),
) -> dict[str, Any]:
    """Store the grid: a summaries-only model session per condition and setting
    (``add_runs``), and the example runs in full via ``experiment.model_recording``.

    ``db``: the command's database; a URL, or None for the simulations' database
    (:mod:`data.database`), is opened here. Returns the database (display form),
    session ids per setting (``constants.setting_key``) and condition, and example
    run ids per setting and panel.
    """
    from soclab.data.database import SIMULATIONS, as_database
    from soclab.data.recorder import Recorder
    from soclab.experiment.model_recording import participant_code, record_simulation

    config = {
        "study": "paper",
        "seeds": int(runs["seed_index"].nunique()),
        "levels": sorted(runs["level_id"].unique().tolist()),
    }
    sessions: dict[str, dict[str, int]] = {}
    example_ids: dict[str, dict[str, int | None]] = {}
    with Recorder(as_database(db, write=True, purpose=SIMULATIONS)) as rec:
        where = rec.where
        for cond in conditions:
            sub = runs[
                (runs["noise"] == cond.noise)
                & (runs["ccl"] == cond.ccl)
                & (runs["condition"] == cond.name)
            ]
            sid = rec.start_session(
                participant_code=participant_code(cond.params),
                kind="model",
                mode="sim",
                master_seed=int(master_seed),
                config=dict(config, condition=cond.name, noise=cond.noise, ccl=cond.ccl),
                model_params=cond.params.to_dict(),
                summaries_only=True,
            )
            specs = [
                {
                    "level_id": r["level_id"],
                    "level_hash": r["level_hash"],
                    "seed": int(r["seed"]),
                    "order": i,
                    "summary": _summary(r),
                }
                for i, (_, r) in enumerate(sub.iterrows())
            ]
            rec.add_runs(sid, specs)
            rec.end_session(sid, status="completed")
            sessions.setdefault(cond.setting, {})[cond.name] = sid
        for ex in examples:
            (rid,) = record_simulation(
                rec,
                ex.level,
                ex.result,
                master_seed=master_seed,
                config={
                    "study": "paper-example",
                    "panel": ex.panel,
                    "noise": ex.noise,
                    "ccl": ex.ccl,
                },
            )
            ex.run_id = rid
            example_ids.setdefault(setting_key(ex.noise, ex.ccl), {})[ex.panel] = rid
    return {"db": where, "sessions": sessions, "example_run_ids": example_ids}
