"""Whether a fit's data identify K and the threshold, and how many runs would.

**Rule.** A parameter is *not identified* by a participant's data when its grid
posterior (analysis/fit/optimise.py, "Uncertainty") has stayed close to the flat
prior: its SD is at least :data:`SD_RATIO` (0.8) of the prior's SD on the ten grid
midpoints (0.287), or its 95 % interval covers at least :data:`CELLS_COVERED` (8) of
the ten grid cells, i.e. most of [0, 1].

**How many runs would.** From parameter recovery on the paper levels
(docs/recovery/README.md, crashes and strategy changes, 30 synthetic participants per
replication): the lowest r of the posterior mean over the replications reaches 0.8 for
both K and the threshold at :data:`RUNS_PER_LEVEL_FOR_R08` = 10 runs per paper level
(r(K) 0.85–0.89, r(T) 0.80–0.89); 20 runs give a margin (r(K) 0.91–0.92, r(T)
0.87–0.93), 3 and 5 runs do not reach it (r(K) 0.68). For
study trial levels (e.g. the factorial study) no number has been established.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from soclab.analysis.fit.bank import GRID_INDEX, LATTICE, Observed

#: A posterior SD of at least this share of the prior's SD counts as "close to the prior".
SD_RATIO = 0.8
#: A 95 % interval over at least this many of the grid's cells covers "most of [0, 1]".
CELLS_COVERED = 8
#: Runs per paper level at which recovery gives r >= 0.8 for K and the threshold.
RUNS_PER_LEVEL_FOR_R08 = 10
#: Runs per paper level that reach it with a margin (the bundled ``fitting`` study).
RUNS_PER_LEVEL_WITH_MARGIN = 20
#: The same figure's source.
SOURCE = "docs/recovery/README.md"

_GRID = GRID_INDEX / LATTICE
#: SD of the flat prior on the grid midpoints (0.287).
PRIOR_SD = float(np.std(_GRID))
_CELL = float(_GRID[1] - _GRID[0])


def not_identified(entry: dict[str, Any]) -> bool:
    """The rule of the module docstring for one parameter's ``uncertainty`` entry."""
    lo, hi = entry["ci95"]
    cells = int(round((hi - lo) / _CELL)) + 1
    return entry["sd"] >= SD_RATIO * PRIOR_SD or cells >= CELLS_COVERED


def identifiability(result: Any, observed: Observed) -> dict[str, Any]:
    """Which parameters the data leave unidentified, the runs they have, and the advice."""
    names = [n for n in ("k", "threshold") if not_identified(result.uncertainty[n])]
    runs = [int(observed.counts[lv].shape[0]) for lv in observed.level_ids]
    paper = all(lv not in observed.level_texts for lv in observed.level_ids)
    out: dict[str, Any] = {
        "not_identified": names,
        "rule": f"posterior SD >= {SD_RATIO} x prior SD ({PRIOR_SD:.3f}) or 95 % interval "
        f"over >= {CELLS_COVERED} of the 10 grid cells",
        "runs_per_level_min": min(runs),
        "runs_per_level_for_r08": RUNS_PER_LEVEL_FOR_R08,
        "source": SOURCE,
    }
    out["message"] = message(result, names, min(runs), paper) if names else None
    return out


def message(result: Any, names: list[str], runs: int, paper: bool) -> str:
    """The one line ``soclab fit`` prints when the data cannot identify a parameter."""
    what = "; ".join(
        f"{'K' if n == 'k' else n} (SD {result.uncertainty[n]['sd']:.3f} vs prior "
        f"{PRIOR_SD:.3f}, 95 % {result.uncertainty[n]['ci95'][0]:.2f}..{result.uncertainty[n]['ci95'][1]:.2f})"
        for n in names
    )
    where = (
        ""
        if paper
        else " (measured on the paper levels; for study trials no number is established)"
    )
    return (
        f"not identified by these data: {what}; recovery needs about "
        f"{RUNS_PER_LEVEL_FOR_R08} runs per level for r >= 0.8 ({RUNS_PER_LEVEL_WITH_MARGIN} for a "
        f"margin){where}; this participant has "
        f"{runs} on their least-played level ({SOURCE})"
    )
