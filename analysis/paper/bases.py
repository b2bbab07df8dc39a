"""The claims that use strategy changes, ruled on again with the changes read on other
bases (Kahl et al. 2021, §4.1–4.2).

The paper counts a strategy change as "a significant directional change that is then
kept for at least 6 simulation steps" and does not give the step's length. The main
verdicts (:func:`analysis.paper.stats.evaluate_claims`) read it at the measure's
default 10 ms steps, the environment step of the authors' code
(``analysis.measures.STEP_S``); here the same rules are applied to the same runs with
the changes at 50 ms steps, one ACT-R cycle (``analysis.measures.ACTR_STEP_S``), and
with the model's own
monitor-triggered strategy selections in place of the changes in the input
(model-internal; a person has none). A basis is a renaming of the run columns
(:data:`constants.CHANGE_BASES`), so the rules are the very same code.
"""

from __future__ import annotations

from typing import Any

import pandas as pd
from soclab.analysis.paper.constants import BASIS_CLAIMS, BASIS_LABELS, CHANGE_BASES, MAIN_BASIS


def basis_view(runs: pd.DataFrame, basis: str) -> pd.DataFrame:
    """The runs with the strategy-change columns read on ``basis`` (a key of
    :data:`CHANGE_BASES`): e.g. on ``"50ms"`` ``strategy_changes`` holds the 50 ms count."""
    mapping = CHANGE_BASES[basis]
    if not mapping:
        return runs
    view = runs.copy()
    for name, column in mapping.items():
        view[name] = runs[column]
    return view


def evaluate_all(runs: pd.DataFrame) -> list[dict[str, Any]]:
    """Every claim on the main (10 ms) basis, then the claims of :data:`BASIS_CLAIMS` on
    each other basis. Each claim carries ``basis`` and ``key`` (``"3"``, ``"3@50ms"``)."""
    from soclab.analysis.paper.stats import evaluate_claims

    out = []
    for basis in CHANGE_BASES:
        keep = BASIS_CLAIMS.get(basis)
        for c in evaluate_claims(basis_view(runs, basis)):
            if keep is None or c["id"] in keep:
                key = str(c["id"]) if keep is None else f"{c['id']}@{basis}"
                out.append({**c, "basis": basis, "key": key})
    return out


def claim_label(claim: dict[str, Any]) -> str:
    """How a claim's row is named in the report: its number, and the basis unless it is
    the main one (10 ms)."""
    basis = claim.get("basis", MAIN_BASIS)
    if basis == MAIN_BASIS:
        return str(claim["id"])
    return f"{claim['id']} ({BASIS_LABELS[basis]})"
