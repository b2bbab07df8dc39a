"""Recovery with ratings (``soclab recover --stats counts+ratings``; docs/design.md §7).

What :mod:`analysis.recover` adds when the fit scores the probe ratings:

* **Protocol from a study file** (``--study``, e.g. the bundled ``factorial``): the
  study's trial levels (one per distinct level × condition cell; a cell whose
  condition changes nothing, as drift off on a level without drift, is the same
  level) with their stored TOML text, so the bank and the synthetic participants
  play exactly those levels. ``reps`` is then the number of runs of each trial level.
* **True judgement and mapping parameters.** Each synthetic participant also gets
  ``w_peak`` (peak weight of the peak-end judgement), a ``slope`` and a ``shift`` of
  their cut points, from the same Latin hypercube as K and the threshold: the cut
  between ratings r and r + 1 lies at ``slope·((r - 0.5)/6 + shift)``, i.e. the
  model's default mapping round(1 + 6 j) moved by ``shift`` SoC units (a person who
  rates higher for the same judgement has a negative shift) and blurred by 1/slope.
  Their ratings are drawn from that mapping applied to their own runs' judgements.
* **Estimates.** ``w_peak`` and ``slope`` as fitted; the fitted shift is the mean over
  the fitted cut points of ``c/slope - (r - 0.5)/6`` (r: the category below the cut).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from soclab.analysis.fit.ratings import RatingMapping, add_synthetic_ratings

#: The judgement/mapping parameters a ratings recovery scores, and their design ranges.
RATING_PARAMS: dict[str, tuple[float, float]] = {
    "w_peak": (0.0, 1.0),
    "slope": (8.0, 30.0),
    "shift": (-0.15, 0.15),
}
CATEGORIES = np.arange(1, 8)


def study_levels(study: str) -> tuple[list[str], dict[str, str], dict[str, str]]:
    """Distinct trial levels of a study (in first-appearance order), their TOML text and
    their base levels."""
    from soclab.levels.study import expand, load_study

    ids: list[str] = []
    texts: dict[str, str] = {}
    bases: dict[str, str] = {}
    for t in expand(load_study(study), "R000"):
        if t.level.id not in texts:
            ids.append(t.level.id)
            texts[t.level.id] = t.level_toml()
            bases[t.level.id] = t.base_level
    return ids, texts, bases


def true_mapping(unit: np.ndarray) -> RatingMapping:
    """A participant's true mapping from three numbers in [0, 1) (their design row)."""
    w, slope, shift = (
        lo + u * (hi - lo) for u, (lo, hi) in zip(unit, RATING_PARAMS.values(), strict=True)
    )
    cuts = slope * ((CATEGORIES[:-1] - 0.5) / 6.0 + shift)
    return RatingMapping(float(w), float(slope), cuts, CATEGORIES)


def true_values(mapping: RatingMapping) -> dict[str, float]:
    return {"w_peak": mapping.w_peak, "slope": mapping.slope, "shift": shift_of(mapping)}


def shift_of(mapping: RatingMapping | dict[str, Any]) -> float:
    """The mapping's shift in SoC units (module docstring), from its cut points."""
    m = mapping.as_dict() if isinstance(mapping, RatingMapping) else mapping
    cuts, cats, slope = np.asarray(m["cuts"]), np.asarray(m["categories"]), m["slope"]
    if not cuts.size or slope == 0:
        return float("nan")
    return float(np.mean(cuts / slope - (cats[:-1] - 0.5) / 6.0))


def give_ratings(observed: list[Any], units: np.ndarray, seed: int) -> list[RatingMapping]:
    """Draw each synthetic participant's ratings from their true mapping (seeded per person)."""
    out = []
    for i, (obs, unit) in enumerate(zip(observed, units, strict=True)):
        mapping = true_mapping(unit)
        rng = np.random.default_rng(np.random.SeedSequence([seed, i, 0x7A7]))
        add_synthetic_ratings(obs, mapping, rng)
        out.append(mapping)
    return out


def estimates(fit_ratings: dict[str, Any]) -> dict[str, float]:
    m = fit_ratings["mapping"]
    return {"w_peak": m["w_peak"], "slope": m["slope"], "shift": shift_of(m)}


def rating_recovery(true: list[dict[str, float]], est: list[dict[str, float]]) -> dict[str, Any]:
    """r, bias and RMSE of each judgement/mapping parameter (r None when undefined)."""
    from soclab.analysis.recover.stats import pearson_r

    out: dict[str, Any] = {}
    for name in RATING_PARAMS:
        t = np.array([x[name] for x in true])
        e = np.array([x[name] for x in est])
        ok = np.isfinite(t) & np.isfinite(e)
        err = e[ok] - t[ok]
        out[name] = {
            "r": pearson_r(t[ok], e[ok]),
            "bias": float(err.mean()) if err.size else None,
            "rmse": float(np.sqrt(np.mean(err**2))) if err.size else None,
            "n": int(ok.sum()),
        }
    return out
