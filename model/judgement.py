"""The model's retrospective judgement of control over the period a probe asks about.

A person's SoC rating is a retrospective judgement of a period (since the last
probe, or the whole trial), not a snapshot of the moment the question appears
(docs/design.md §4.6). The model's answer is built the same way, in two steps, all
pure functions on batched arrays of shape (N agents, T ticks):

1. :func:`momentary` — the model's moment-by-moment experience of control: a blend
   of its LL and HL SoC, lowered for a moment after a crash and after a strategy
   change (events the model itself registers).
2. A *judgement form* integrates that signal over the period:

   - :func:`peak_end` — the mean of the worst moment and the final moment
     (Kahneman, Fredrickson, Schreiber & Redelmeier 1993; Fredrickson & Kahneman 1993);
   - :func:`recency_weighted` — step-by-step anchoring and adjustment with a constant
     weight, which weights recent evidence most (Hogarth & Einhorn 1992);
   - :func:`trough` — a low quantile (the minimum by default): the worst moment
     alone (the "peak" component of Redelmeier & Kahneman 1996; Ariely & Carmon 2000).

Every form returns a judgement in [0, 1] per agent, in SoC units; analysis/ordinal.py
maps it onto a person's rating scale. Which form the model uses, and why, is in
model/NOTES.md ("Retrospective judgement").

A period is given per agent as ``start`` (first tick, inclusive) and ``end`` (last
tick, exclusive) indices into the T axis; :func:`probe_periods` derives them from
probe ticks.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from soclab.common.clock import DT

#: Length of one "moment" in seconds: the window a momentary value is averaged over,
#: and how long an event colours the experience. Half a second is the scale of the
#: model's own comparisons (the 150 ms before / 600 ms after a strategy change,
#: docs/design.md §5) and of a felt jolt; a single 16 ms tick is not a moment.
MOMENT_S = 0.5


def _period_mask(start: np.ndarray, end: np.ndarray, n_ticks: int) -> np.ndarray:
    t = np.arange(n_ticks)[None, :]
    mask = (t >= np.asarray(start)[:, None]) & (t < np.asarray(end)[:, None])
    if not mask.any(axis=1).all():
        bad = int(np.flatnonzero(~mask.any(axis=1))[0])
        raise ValueError(f"agent {bad}: empty period [{start[bad]}, {end[bad]})")
    return mask


def _hold(events: np.ndarray, ticks: int) -> np.ndarray:
    """True for ``ticks`` ticks from each event on (the moment an event colours)."""
    c = np.cumsum(events, axis=1, dtype=np.int64)
    lagged = np.zeros_like(c)
    lagged[:, ticks:] = c[:, :-ticks] if ticks < c.shape[1] else 0
    return (c - lagged) > 0


def momentary(
    ll: np.ndarray,
    hl: np.ndarray,
    crash: np.ndarray | None = None,
    switch: np.ndarray | None = None,
    *,
    w_hl: float = 0.5,
    crash_level: float = 0.0,
    switch_drop: float = 0.1,
    dt: float = DT,
) -> np.ndarray:
    """Moment-by-moment experienced control, (N, T) in [0, 1].

    ``w_hl·HL + (1 - w_hl)·LL`` (LL alone where HL is NaN, as for the baseline). For
    one moment (:data:`MOMENT_S`) after a crash the experience is at most
    ``crash_level`` (0: a crash is a moment without control), and after a strategy
    change it is ``switch_drop`` lower (the model noticed that its plan failed).
    """
    ll = np.asarray(ll, dtype=float)
    hl = np.asarray(hl, dtype=float)
    m = np.where(np.isnan(hl), ll, w_hl * hl + (1.0 - w_hl) * ll)
    ticks = max(1, round(MOMENT_S / dt))
    if switch is not None and switch_drop:
        m = m - switch_drop * _hold(np.asarray(switch, dtype=bool), ticks)
    if crash is not None:
        m = np.where(_hold(np.asarray(crash, dtype=bool), ticks), np.minimum(m, crash_level), m)
    return np.clip(m, 0.0, 1.0)


def smoothed(m: np.ndarray, mask: np.ndarray, window: int) -> np.ndarray:
    """Causal moving average over the last ``window`` ticks inside the period (NaN outside)."""
    x = np.where(mask, m, 0.0)
    c = np.cumsum(x, axis=1)
    n = np.cumsum(mask, axis=1, dtype=float)
    c_lag = np.zeros_like(c)
    n_lag = np.zeros_like(n)
    if window < c.shape[1]:
        c_lag[:, window:] = c[:, :-window]
        n_lag[:, window:] = n[:, :-window]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (c - c_lag) / (n - n_lag)
    return np.where(mask, out, np.nan)


def peak_end_parts(
    m: np.ndarray,
    start: np.ndarray,
    end: np.ndarray,
    *,
    moment_s: float = MOMENT_S,
    dt: float = DT,
) -> tuple[np.ndarray, np.ndarray]:
    """The two moments the peak-end rule uses: (worst moment, final moment) of each period.

    Moments are ``moment_s`` causal moving averages of ``m`` inside the period. Kept
    apart from :func:`peak_end_combine` so that a fit can vary ``w_peak`` on stored
    parts without re-simulating (analysis/fit/ratings.py).
    """
    mask = _period_mask(start, end, m.shape[1])
    s = smoothed(m, mask, max(1, round(moment_s / dt)))
    worst = np.nanmin(s, axis=1)
    final = s[np.arange(m.shape[0]), np.asarray(end) - 1]
    return worst, final


def peak_end_combine(
    worst: np.ndarray | float, final: np.ndarray | float, w_peak: float = 0.5
) -> np.ndarray:
    """Peak-end rule, the judgement from its parts: ``w_peak·worst + (1 - w_peak)·final``."""
    return w_peak * np.asarray(worst) + (1.0 - w_peak) * np.asarray(final)


def peak_end(
    m: np.ndarray,
    start: np.ndarray,
    end: np.ndarray,
    *,
    w_peak: float = 0.5,
    moment_s: float = MOMENT_S,
    dt: float = DT,
) -> np.ndarray:
    """Peak-end rule: ``w_peak·(worst moment) + (1 - w_peak)·(final moment)``.

    Kahneman, Fredrickson, Schreiber & Redelmeier (1993), "When more pain is preferred
    to less: adding a better end", Psychological Science 4, 401-405; Fredrickson &
    Kahneman (1993), "Duration neglect in retrospective evaluations of affective
    episodes", JPSP 65, 45-55: a retrospective evaluation is predicted by the average
    of the most intense and the final moment, and the duration hardly counts. For
    control the most intense moment is the one with the least control. Moments are
    ``moment_s`` moving averages; ``w_peak = 0.5`` is the plain average of the rule.
    """
    worst, final = peak_end_parts(m, start, end, moment_s=moment_s, dt=dt)
    return peak_end_combine(worst, final, w_peak)


def recency_weighted(
    m: np.ndarray,
    start: np.ndarray,
    end: np.ndarray,
    *,
    half_life_s: float = 5.0,
    dt: float = DT,
) -> np.ndarray:
    """Belief adjustment with a constant weight: an exponentially recency-weighted mean.

    Hogarth & Einhorn (1992), "Order effects in belief updating: the belief-adjustment
    model", Cognitive Psychology 24, 1-55: evidence is taken in step by step,
    S_k = S_{k-1} + w·(x_k - S_{k-1}) (averaging mode, adjustment relative to the
    current anchor); a constant weight w yields recency. Each tick is a step, the
    anchor is the period's first moment, and w is set by the half-life of a piece of
    evidence's influence: w = 1 - 2^(-dt / half_life_s). Closed form of the recursion:
    the anchor keeps (1 - w)^(n-1), step k gets w·(1 - w)^(n-1-k).
    """
    mask = _period_mask(start, end, m.shape[1])
    w = 1.0 - 2.0 ** (-dt / half_life_s)
    t = np.arange(m.shape[1])[None, :]
    first = t == np.asarray(start)[:, None]
    age = (np.asarray(end)[:, None] - 1 - t).astype(float)  # steps until the period ends
    weight = np.where(first, (1.0 - w) ** age, w * (1.0 - w) ** age)
    weight = np.where(mask, weight, 0.0)
    return np.sum(weight * np.where(mask, m, 0.0), axis=1) / np.sum(weight, axis=1)


def trough(
    m: np.ndarray,
    start: np.ndarray,
    end: np.ndarray,
    *,
    q: float = 0.0,
    moment_s: float = MOMENT_S,
    dt: float = DT,
) -> np.ndarray:
    """The worst moment alone: the ``q`` quantile of the moments (q = 0: the minimum).

    The "peak" component of the peak-end rule taken by itself (Redelmeier & Kahneman
    1996, Pain 66, 3-8, where peak intensity alone predicted retrospective ratings
    well; Ariely & Carmon 2000, J. Behav. Decis. Making 13, 191-201, on summary
    features of experiences). A small ``q`` > 0 makes it robust to a single bad moment.
    """
    mask = _period_mask(start, end, m.shape[1])
    s = smoothed(m, mask, max(1, round(moment_s / dt)))
    return np.nanquantile(s, q, axis=1) if q > 0 else np.nanmin(s, axis=1)


def snapshot(m: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """The value at the probe's moment (the last tick): the answer without memory."""
    _period_mask(start, end, m.shape[1])
    return m[np.arange(m.shape[0]), np.asarray(end) - 1]


#: Judgement forms by name, for the command line and the comparison.
FORMS: dict[str, Callable[..., np.ndarray]] = {
    "peak_end": peak_end,
    "recency": recency_weighted,
    "trough": trough,
    "snapshot": snapshot,
}
#: The form the model uses (model/NOTES.md, "Retrospective judgement").
DEFAULT_FORM = "peak_end"


def probe_periods(
    probe_ticks: np.ndarray, *, scope: str = "since_last", first_tick: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """(start, end) per probe, as indices into a trace whose index 0 is ``first_tick``.

    ``probe_ticks`` are the trace indices at which probes fell due, in order. Scope
    ``since_last``: from the previous probe (the first from the trial start);
    ``trial``: from the trial start. The probe's own tick is included.
    """
    p = np.asarray(probe_ticks, dtype=np.int64)
    if scope not in ("since_last", "trial"):
        raise ValueError(f"probe scope must be 'since_last' or 'trial', got {scope!r}")
    end = p + 1
    if scope == "trial":
        return np.full(p.shape, first_tick), end
    start = np.concatenate([[first_tick], end[:-1]]) if p.size else p
    return start, end


def judge(
    ll: np.ndarray,
    hl: np.ndarray,
    crash: np.ndarray | None,
    switch: np.ndarray | None,
    start: np.ndarray,
    end: np.ndarray,
    *,
    form: str = DEFAULT_FORM,
    momentary_params: dict | None = None,
    **form_params: float,
) -> np.ndarray:
    """The judgement of each agent's period: :func:`momentary`, then the named form."""
    if form not in FORMS:
        raise ValueError(f"judgement form must be one of {', '.join(FORMS)}, got {form!r}")
    m = momentary(ll, hl, crash, switch, **(momentary_params or {}))
    return FORMS[form](m, np.asarray(start), np.asarray(end), **form_params)
