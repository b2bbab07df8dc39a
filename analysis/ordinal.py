"""A person's response mapping: from a judgement of control onto their rating scale.

People use a rating scale in their own way: one spreads over 1-7, another stays
within 4-7. Reading ratings as numbers would make the second look like a person
with a different sense of control, when only the mapping differs. So each
participant gets an ordinal (cumulative-link) model of their own (docs/design.md
§4.6, §7)::

    P(rating <= k | j) = F(c_k - beta * j)

with ``j`` the judgement of the period a probe asked about (model/judgement.py, in
SoC units), ``beta`` how strongly the ratings follow it and ``c_k`` the person's cut
points between the categories they used. Fitted by maximum likelihood with
statsmodels' ``OrderedModel`` (logit link by default), on the categories the person
actually used, so a narrow scale use costs nothing but cut points.

What cannot be estimated is said, not hidden: too few ratings, constant ratings, a
judgement that does not vary, or ratings perfectly ordered by the judgement
(separation: no finite slope) give an :class:`OrdinalFit` with ``ok = False`` and
the ``reason``; nothing raises for those. Bad data (ratings off the scale, NaN)
raises ``BadInput``.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import stats
from soclab.common.errors import BadInput

#: Fewest ratings a mapping is fitted from (a slope and at least one cut point).
MIN_RATINGS = 8
#: Largest |slope| (latent units per SoC unit) taken as finite; beyond it the ratings
#: are (close to) perfectly ordered by the judgement and the MLE runs off.
MAX_SLOPE = 200.0
_LINKS = {"logit": stats.logistic, "probit": stats.norm}


@dataclass(frozen=True)
class OrdinalFit:
    """One participant's fitted mapping, or why there is none (``ok`` False)."""

    participant: str | None
    ok: bool
    reason: str | None
    n: int
    categories: np.ndarray  # the ratings the person used, ascending
    slope: float = float("nan")
    slope_se: float = float("nan")
    cuts: np.ndarray = field(default_factory=lambda: np.zeros(0))  # len(categories) - 1
    llf: float = float("nan")
    aic: float = float("nan")
    bic: float = float("nan")
    link: str = "logit"
    judgements: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def n_params(self) -> int:
        return 1 + len(self.cuts)

    def proba(self, judgement: np.ndarray | float) -> np.ndarray:
        """P(rating = category | judgement), shape (n, len(categories))."""
        self._need()
        j = np.atleast_1d(np.asarray(judgement, dtype=float))
        cdf = _LINKS[self.link].cdf(self.cuts[None, :] - self.slope * j[:, None])
        upper = np.concatenate([cdf, np.ones((len(j), 1))], axis=1)
        lower = np.concatenate([np.zeros((len(j), 1)), cdf], axis=1)
        return upper - lower

    def expected_rating(self, judgement: np.ndarray | float) -> np.ndarray:
        """The mean rating this person gives for a judgement."""
        return self.proba(judgement) @ self.categories.astype(float)

    def sample(self, judgement: np.ndarray | float, rng: np.random.Generator) -> np.ndarray:
        """Ratings drawn from the mapping (for simulated participants)."""
        p = self.proba(judgement)
        u = rng.random(len(p))[:, None]
        return self.categories[np.minimum((u > np.cumsum(p, axis=1)).sum(axis=1), len(p[0]) - 1)]

    def implied_judgement(self, rating: np.ndarray | float) -> np.ndarray:
        """What a rating says about the judgement, on the person's own mapping.

        E[j | rating] over the judgements the mapping was fitted on, weighted by how
        likely each makes the rating: the same underlying judgement reads the same
        whether the person used 1-7 or only 4-7.
        """
        self._need()
        r = np.atleast_1d(np.asarray(rating))
        idx = np.searchsorted(self.categories, r)
        bad = (idx >= len(self.categories)) | (
            self.categories[np.minimum(idx, len(self.categories) - 1)] != r
        )
        if bad.any():
            raise BadInput(
                f"participant {self.participant}: rating {r[bad][0]!r} is not one they used "
                f"({', '.join(map(str, self.categories))})"
            )
        like = self.proba(self.judgements)[:, idx]  # (n_fit, n_ratings)
        return (self.judgements @ like) / like.sum(axis=0)

    def _need(self) -> None:
        if not self.ok:
            raise ValueError(f"participant {self.participant}: no mapping ({self.reason})")


def _check(judgement: np.ndarray, rating: np.ndarray, scale: tuple[int, int], who: str) -> None:
    if judgement.shape != rating.shape or judgement.ndim != 1:
        raise BadInput(f"{who}: judgements and ratings must be 1-D of one length")
    if np.isnan(judgement).any() or np.isnan(rating).any():
        raise BadInput(f"{who}: judgements and ratings must not be missing (NaN)")
    lo, hi = scale
    off = (rating < lo) | (rating > hi) | (rating != np.round(rating))
    if off.any():
        raise BadInput(
            f"{who}: rating {rating[off][0]:g} is not a whole number on the {lo}-{hi} scale"
        )


def fit_mapping(
    judgement: np.ndarray,
    rating: np.ndarray,
    *,
    participant: str | None = None,
    scale: tuple[int, int] = (1, 7),
    link: str = "logit",
    min_ratings: int = MIN_RATINGS,
) -> OrdinalFit:
    """Fit one participant's cut points and slope; see the module docstring."""
    if link not in _LINKS:
        raise BadInput(f"ordinal link must be one of {', '.join(_LINKS)}, got {link!r}")
    who = f"participant {participant}" if participant is not None else "ratings"
    j = np.asarray(judgement, dtype=float).ravel()
    r = np.asarray(rating, dtype=float).ravel()
    _check(j, r, scale, who)
    cats = np.unique(r).astype(int)
    base = {"participant": participant, "n": len(r), "categories": cats, "link": link}

    def flagged(reason: str) -> OrdinalFit:
        return OrdinalFit(ok=False, reason=reason, judgements=j, **base)

    if len(r) < min_ratings:
        return flagged(f"too few ratings ({len(r)}; a mapping needs at least {min_ratings})")
    if len(cats) < 2:
        return flagged(f"constant ratings (all {cats[0]}): no cut points can be estimated")
    if np.ptp(j) == 0:
        return flagged("the judgement does not vary across these ratings: no slope")
    from statsmodels.miscmodels.ordinal_model import OrderedModel

    endog = pd.Series(pd.Categorical(r.astype(int), categories=cats, ordered=True))
    model = OrderedModel(endog, pd.DataFrame({"judgement": j}), distr=link)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # convergence trouble is judged below, not printed
        res = model.fit(method="bfgs", disp=False, maxiter=2000)
    slope = float(res.params.iloc[0])
    cuts = np.asarray(model.transform_threshold_params(res.params.to_numpy()))[1:-1]
    converged = bool(res.mle_retvals.get("converged", True))
    if not np.isfinite(slope) or abs(slope) > MAX_SLOPE or not converged:
        return flagged(
            "the ratings are (nearly) perfectly ordered by the judgement (separation): "
            "the slope has no finite estimate"
        )
    se = float(np.sqrt(res.cov_params().iloc[0, 0])) if np.isfinite(res.bse.iloc[0]) else np.nan
    k = 1 + len(cuts)
    return OrdinalFit(
        ok=True,
        reason=None,
        slope=slope,
        slope_se=se,
        cuts=cuts,
        llf=float(res.llf),
        aic=float(2 * k - 2 * res.llf),
        bic=float(k * np.log(len(r)) - 2 * res.llf),
        judgements=j,
        **base,
    )


def fit_participants(
    df: pd.DataFrame,
    *,
    participant: str = "participant",
    judgement: str = "judgement",
    rating: str = "rating",
    **kwargs,
) -> Mapping[str, OrdinalFit]:
    """One mapping per participant of a long table (one row per probe answer)."""
    missing = [c for c in (participant, judgement, rating) if c not in df.columns]
    if missing:
        raise BadInput(f"ratings table: missing column(s) {', '.join(missing)}")
    return {
        str(code): fit_mapping(
            g[judgement].to_numpy(), g[rating].to_numpy(), participant=str(code), **kwargs
        )
        for code, g in df.groupby(participant, sort=True)
    }


def summary(fits: Mapping[str, OrdinalFit]) -> pd.DataFrame:
    """One row per participant: n, categories used, slope (SE), cut points, AIC, or the reason."""
    rows = []
    for code, f in fits.items():
        rows.append(
            {
                "participant": code,
                "n": f.n,
                "categories": f"{f.categories.min()}-{f.categories.max()}" if f.n else "",
                "ok": f.ok,
                "slope": f.slope,
                "slope_se": f.slope_se,
                "cuts": " ".join(f"{c:.2f}" for c in f.cuts),
                "aic": f.aic,
                "reason": f.reason or "",
            }
        )
    return pd.DataFrame(rows)
