"""HL SoC, action monitoring and the explanation of low SoC in the CCL (paper §3.4.4,
eq. 7; design §4.3).

Eq. 7 moves HL SoC toward LL SoC in steps of 0.1 every 50 ms; the authors' code
(COMPAS ``cognitive_model.lisp``) also raises it when a strategy is selected and
lowers it when the action field is found depleted. Action monitoring compares it with
the CCL threshold; COMPAS then explains the failure by a stronger disturbance than it
assumed. :class:`soclab.model.ccl.CCL` calls each of these on its cycle.
"""

from __future__ import annotations

import numpy as np
from soclab.model.memory import DISTURBANCE_NAMES

#: The strongest explanation (an unpredictable disturbance).
D_STOCHASTIC = DISTURBANCE_NAMES.index("stochastic")

#: HL SoC is held in integer hundredths: eq. 7's steps of 0.1 and COMPAS's depletion
#: penalty of 0.14 are then exact and never accumulate rounding error.
HL_UNITS = 100
#: Eq. 7's step (0.1) in HL units.
HL_STEP = HL_UNITS // 10
# 0-d arrays of the constants (numpy converts a Python number anew in every call)
_C_0, _C_UNITS, _C_TENTH = np.array(0), np.array(HL_UNITS), np.array(0.1)


def hl_soc_update(hl_units: np.ndarray, ll_soc: np.ndarray) -> np.ndarray:
    """Eq. 7, every 50 ms: +0.1 if LL > HL; −0.1 if LL < HL − 0.1; clipped to [0, 1].

    HL SoC is held in integer hundredths (``hl_units``, :data:`HL_UNITS` = 1.0) so
    that it moves in exact steps of 0.1 and never accumulates rounding error.
    """
    hl = hl_units / _C_UNITS
    step = np.subtract(ll_soc > hl, ll_soc < hl - _C_TENTH, dtype=np.int64)
    return np.minimum(np.maximum(hl_units + step * HL_STEP, _C_0), _C_UNITS)


def selection_boost(hl_units: np.ndarray, boost_units: np.ndarray) -> np.ndarray:
    """HL SoC after a selection: + soc_boost × CCL threshold, at most 1.

    COMPAS ``select-strategy-1/2/3`` (``increase-soc =soc (* =soc-boost =threshold)``,
    ``soc-boost`` 2 in ``actr.py`` ``run``): a new strategy restores confidence in
    proportion to the level at which the CCL acts. ``boost_units`` is that amount in
    HL units per agent (0: no boost).
    """
    return np.minimum(hl_units + boost_units, _C_UNITS)


def depletion_penalty(hl_units: np.ndarray, penalty_units: int) -> np.ndarray:
    """HL SoC when the action field is found depleted: − penalty, at least 0.

    COMPAS ``select-strategy-no-left`` (``reduce-soc =soc 0.14``); paper §3.4.4: "If
    the action field is depleted and the situation has not changed, HL SoC would have
    to be reduced significantly".
    """
    return np.maximum(hl_units - penalty_units, _C_0)


def monitor_triggers(
    hl_soc: np.ndarray, threshold: np.ndarray, since_selection: np.ndarray, window: float
) -> np.ndarray:
    """Action monitoring (§3.4.4): HL SoC below the CCL threshold, outside the 300 ms window."""
    return (hl_soc < threshold) & (since_selection >= window)


def escalate_disturbance(assumed: np.ndarray) -> np.ndarray:
    """The next stronger explanation of a failing strategy: none → weak → medium →
    strong → stochastic (COMPAS ``low-soc-no/weak/medium/strong-disturbance``);
    stochastic stays (``low-soc-stochastic-disturbance``)."""
    return np.minimum(assumed + 1, D_STOCHASTIC)
