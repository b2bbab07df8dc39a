"""The probe ratings as data of the fit (``--stats counts+ratings``; docs/design.md §4.6, §7).

A participant's 1-7 ratings are scored beside their crash and strategy-change counts.
At a candidate θ = (K, threshold) the simulation bank holds, for every run of every
level, the model's answer to each of the level's probes as its two peak-end parts
(worst and final moment; model/judgement.py). A rating is scored in two steps:

1. **Judgement.** ``j = w_peak·worst + (1 - w_peak)·final`` (the peak-end rule;
   ``w_peak`` is the judgement parameter, free in the fit, default 0.5).
2. **Response mapping.** The participant's own cumulative-logit mapping, as
   analysis/ordinal.py fits it with statsmodels' ``OrderedModel``:
   ``P(rating <= c_k | j) = logistic(c_k - beta·j)``, with cut points only between
   the categories the participant used.

The simulated runs of a level are not the participant's run, so the probability of an
observed rating is the mean of P(rating | j_s) over the R simulated runs s (a
simulated marginal likelihood), taken over the runs whose crash outcome (a crash or
none) matches the participant's run when the bank has such runs: a person's rating
of a trial depends most on whether they crashed (model/NOTES.md, "Retrospective
judgement"), and the counts term
already scores how often they crash. Ratings are independent given θ and the mapping.

The mapping and ``w_peak`` are profiled out: for each θ they are set to their maximum
likelihood (L-BFGS-B, warm-started), so the fit's search over θ is unchanged and each
θ gets its best ratings log-likelihood. The parameters count in AIC and BIC (``k``:
2 for θ, then 1 + 1 + the number of cut points).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import optimize
from scipy.special import expit, logit
from soclab.analysis.fit.bank import Observed
from soclab.common.errors import BadInput

#: Fewest ratings the ratings term is fitted from (as analysis/ordinal.py MIN_RATINGS).
MIN_RATINGS = 8
#: Bound of |slope| (latent units per SoC unit), as analysis/ordinal.py MAX_SLOPE.
MAX_SLOPE = 200.0
#: The judgement parameter's default (model/judgement.py peak_end).
W_PEAK = 0.5


@dataclass(frozen=True)
class RatingMapping:
    """Judgement parameter and response mapping of one participant."""

    w_peak: float
    slope: float
    cuts: np.ndarray  # len(categories) - 1, ascending
    categories: np.ndarray  # the ratings used, ascending

    def judgement(self, parts: np.ndarray) -> np.ndarray:
        """Peak-end judgement from (..., 2) parts (worst, final)."""
        return self.w_peak * parts[..., 0] + (1.0 - self.w_peak) * parts[..., 1]

    def proba(self, j: np.ndarray) -> np.ndarray:
        """P(rating = category | j), shape (*j.shape, n_categories)."""
        cext = np.concatenate([[-np.inf], self.cuts, [np.inf]])
        cdf = expit(cext - self.slope * np.asarray(j, dtype=float)[..., None])
        return np.diff(cdf, axis=-1)

    def sample(self, j: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Ratings drawn from the mapping (synthetic participants of recovery)."""
        p = self.proba(j)
        u = rng.random(p.shape[:-1])[..., None]
        k = np.minimum((u > np.cumsum(p, axis=-1)).sum(axis=-1), p.shape[-1] - 1)
        return self.categories[k].astype(float)

    def as_dict(self) -> dict[str, Any]:
        return {
            "w_peak": float(self.w_peak),
            "slope": float(self.slope),
            "cuts": [float(c) for c in self.cuts],
            "categories": [int(c) for c in self.categories],
        }

    @property
    def n_params(self) -> int:
        return 2 + len(self.cuts)


@dataclass
class RatingData:
    """A participant's ratings flattened: one entry per answered probe."""

    level_index: np.ndarray  # into the bank's level ids
    probe: np.ndarray  # the probe's index in its level
    y: np.ndarray  # category index into ``categories``
    crashed: np.ndarray  # the participant crashed in that run
    categories: np.ndarray
    reason: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.y.size)

    @property
    def ok(self) -> bool:
        return self.reason is None

    @classmethod
    def from_observed(cls, observed: Observed, level_ids: Sequence[str]) -> RatingData:
        li, pr, ys, cr = [], [], [], []
        for i, lv in enumerate(level_ids):
            r = observed.ratings.get(lv)
            if r is None:
                continue
            crashed = observed.counts[lv][:, 0] > 0
            runs, probes = np.nonzero(np.isfinite(r))
            li += [i] * len(runs)
            pr += probes.tolist()
            ys += r[runs, probes].tolist()
            cr += crashed[runs].tolist()
        y = np.asarray(ys, dtype=float)
        cats = np.unique(y).astype(int)
        data = cls(
            level_index=np.asarray(li, dtype=np.int64),
            probe=np.asarray(pr, dtype=np.int64),
            y=np.searchsorted(cats, y).astype(np.int64),
            crashed=np.asarray(cr, dtype=bool),
            categories=cats,
        )
        if data.n < MIN_RATINGS:
            data.reason = f"too few ratings ({data.n}; the ratings term needs {MIN_RATINGS})"
        elif cats.size < 2:
            data.reason = f"constant ratings (all {cats[0]}): no cut points can be estimated"
        return data


def rating_inputs(
    data: RatingData, parts: np.ndarray, sim_crashes: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Worst, final and weight (n, R) of each rating's simulated answers at one candidate.

    ``parts`` is (L, R, Q, 2), ``sim_crashes`` (L, R) crash counts of the same runs. The
    weight is 1 for a run that answered that probe and whose crash outcome matches the
    participant's run (all answering runs when none matches), 0 otherwise.
    """
    p = parts[data.level_index, :, data.probe]  # (n, R, 2)
    valid = np.isfinite(p[..., 0])
    match = valid & ((sim_crashes[data.level_index] > 0) == data.crashed[:, None])
    weight = np.where(match.any(axis=1)[:, None], match, valid).astype(float)
    return np.nan_to_num(p[..., 0]), np.nan_to_num(p[..., 1]), weight


def _unpack(x: np.ndarray) -> tuple[float, float, np.ndarray]:
    cuts = np.concatenate([[x[2]], x[2] + np.cumsum(np.exp(x[3:]))])
    return float(x[0]), float(x[1]), cuts


def ratings_loglik_of(
    mapping: RatingMapping, data: RatingData, inputs: tuple[np.ndarray, ...]
) -> float:
    """Log-likelihood of the ratings under one mapping, from :func:`rating_inputs`."""
    worst, final, weight = inputs
    j = mapping.w_peak * worst + (1.0 - mapping.w_peak) * final
    cext = np.concatenate([[-np.inf], mapping.cuts, [np.inf]])
    hi = expit(cext[data.y + 1][:, None] - mapping.slope * j)
    lo = expit(cext[data.y][:, None] - mapping.slope * j)
    den = weight.sum(axis=1)
    like = np.where(den > 0, ((hi - lo) * weight).sum(axis=1) / np.maximum(den, 1), 0.0)
    return float(np.log(np.maximum(like, 1e-300)).sum())


def _start(data: RatingData, inputs: tuple[np.ndarray, ...]) -> np.ndarray:
    """Starting point: w 0.5, slope 10, cuts at the logits of the cumulative shares."""
    worst, final, weight = inputs
    j = 0.5 * worst + 0.5 * final
    jm = float((j * weight).sum() / max(weight.sum(), 1))
    share = np.cumsum(np.bincount(data.y, minlength=data.categories.size))[:-1] / data.n
    c = logit(np.clip(share, 0.02, 0.98)) + 10.0 * jm
    steps = np.log(np.maximum(np.diff(c), 1e-3))
    return np.concatenate([[0.5, 10.0, c[0]], steps])


def ratings_neg_and_grad(
    x: np.ndarray, data: RatingData, inputs: tuple[np.ndarray, ...]
) -> tuple[float, np.ndarray]:
    """Negative ratings log-likelihood at packed parameters ``x`` and its exact gradient.

    ``x`` = (w_peak, slope, first cut point, log steps between cut points); the value
    is :func:`ratings_loglik_of`'s. With p_is = σ(c_{y+1} - b·j_is) - σ(c_y - b·j_is)
    and σ' = σ(1 - σ): ∂p/∂c_{y+1} = σ'_hi, ∂p/∂c_y = -σ'_lo, ∂p/∂b = -j·(σ'_hi - σ'_lo),
    ∂p/∂w = -b·(worst - final)·(σ'_hi - σ'_lo); the steps enter through the chain rule
    of c_k = c_1 + Σ_{m<k} exp(step_m). A rating whose likelihood is floored (1e-300)
    contributes no gradient.
    """
    worst, final, weight = inputs
    w, b, cuts = _unpack(x)
    j = w * worst + (1.0 - w) * final
    cext = np.concatenate([[-np.inf], cuts, [np.inf]])
    hi = expit(cext[data.y + 1][:, None] - b * j)
    lo = expit(cext[data.y][:, None] - b * j)
    den = np.maximum(weight.sum(axis=1), 1.0)
    wt = weight / den[:, None]
    like = ((hi - lo) * wt).sum(axis=1)
    live = like > 1e-300
    f = float(np.log(np.where(live, like, 1e-300)).sum())
    inv = np.where(live, 1.0 / np.where(live, like, 1.0), 0.0)[:, None] * wt
    dh, dl = hi * (1.0 - hi), lo * (1.0 - lo)
    g_w = float((inv * (-b) * (worst - final) * (dh - dl)).sum())
    g_b = float((inv * (-j) * (dh - dl)).sum())
    n_cuts = cuts.size
    g_c = np.zeros(n_cuts + 2)  # by index into cext; the infinite ends are dropped
    np.add.at(g_c, data.y + 1, (inv * dh).sum(axis=1))
    np.add.at(g_c, data.y, -(inv * dl).sum(axis=1))
    g_c = g_c[1 : n_cuts + 1]
    tail = np.cumsum(g_c[::-1])[::-1]  # Σ_{k >= m} ∂/∂c_k
    g_steps = np.exp(x[3:]) * tail[1:]
    grad = np.concatenate([[g_w, g_b, tail[0]], g_steps])
    return -f, -grad


def profile_mapping(
    data: RatingData, inputs: tuple[np.ndarray, ...], x0: np.ndarray | None = None
) -> tuple[float, RatingMapping, np.ndarray]:
    """The best mapping and ``w_peak`` at one candidate: (log-likelihood, mapping, x).

    L-BFGS-B with the exact gradient (:func:`ratings_neg_and_grad`), from the data's
    own starting point and from ``x0`` (the previous candidate's optimum) when given.
    """
    cats = data.categories
    bounds = [(0.0, 1.0), (-MAX_SLOPE, MAX_SLOPE), (-100.0, 100.0)] + [(-8.0, 5.0)] * (
        cats.size - 2
    )
    best = None
    starts = [_start(data, inputs)] + ([np.asarray(x0)] if x0 is not None else [])
    for x in starts:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = optimize.minimize(
                ratings_neg_and_grad,
                np.clip(x, *np.array(bounds).T),
                args=(data, inputs),
                jac=True,
                method="L-BFGS-B",
                bounds=bounds,
            )
        if best is None or res.fun < best.fun:
            best = res
    w, b, cuts = _unpack(best.x)
    return -float(best.fun), RatingMapping(w, b, cuts, cats), best.x


class RatingsTerm:
    """The ratings log-likelihood of one participant at lattice points, cached."""

    def __init__(self, data: RatingData, bank: Any) -> None:
        if not data.ok:
            raise BadInput(f"--stats counts+ratings: {data.reason}")
        self.data = data
        self.bank = bank
        self._cache: dict[Any, tuple[float, RatingMapping]] = {}
        self._x: np.ndarray | None = None

    def loglik(self, indices: Sequence[Any]) -> np.ndarray:
        todo = [i for i in dict.fromkeys(indices) if i not in self._cache]
        if todo:
            parts = self.bank.parts(todo)
            crashes = self.bank.stats(todo)[..., 0]
            for m, idx in enumerate(todo):
                inputs = rating_inputs(self.data, parts[m], crashes[m])
                ll, mapping, self._x = profile_mapping(self.data, inputs, self._x)
                self._cache[idx] = (ll, mapping)
        return np.array([self._cache[i][0] for i in indices])

    def mapping(self, index: Any) -> RatingMapping:
        self.loglik([index])
        return self._cache[index][1]


def add_synthetic_ratings(
    observed: Observed, mapping: RatingMapping, rng: np.random.Generator
) -> Observed:
    """Give a synthetic participant ratings: its own answers' parts through ``mapping``."""
    observed.ratings = {}
    for lv, parts in observed.parts.items():
        r = np.full(parts.shape[:2], np.nan)
        ok = np.isfinite(parts[..., 0])
        if ok.any():
            r[ok] = mapping.sample(mapping.judgement(parts[ok]), rng)
        observed.ratings[lv] = r
    return observed
