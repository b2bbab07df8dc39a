"""The CCL's symbolic states and codes (model/ccl.py): decision states of the goal
buffer, the reasons of a selection and the codes that mean "nothing"."""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class Decision(IntEnum):
    """Decision state of the goal buffer: which production may fire next."""

    IDLE = 0  # monitoring (monitor-soc) or nothing to do
    RETRIEVING = 1  # a retrieval was requested: build-field fires next
    SELECT = 2  # select-strategy fires next
    EXECUTE = 3  # set-goal fires next
    EXPLAIN = 4  # explain-soc fires next


class Reason(IntEnum):
    """Why the current intention is being selected (the ``reason`` of its event)."""

    SITUATION = 0  # a new situation was noticed
    MONITOR = 1  # action monitoring: HL SoC below the CCL threshold
    REGENERATE = 2  # the action field was depleted and regenerated


class Code(IntEnum):
    """Codes that mean "nothing" in the CCL's integer buffers."""

    NONE = -1  # no strategy, no intention, an empty action-field slot, no formation yet
    UNENCODED = -2  # lead obstacle before any encoding (vision's "no lead obstacle" is -1)


# the enum values as 0-d arrays (numpy converts an IntEnum member slowly, ~5 µs a call)
IDLE, RETRIEVING, SELECT, EXECUTE, EXPLAIN = (np.array(int(v)) for v in Decision)
BY_SITUATION, BY_MONITOR, BY_REGENERATE = (np.array(int(v)) for v in Reason)
NO_CODE, UNENCODED = (np.array(int(v)) for v in Code)
