"""The game clock: one tick every 1/60 s, for participants and models alike (docs/design.md §1).

Every layer that turns ticks into seconds (the engine, the model's CCL cycle and
judgements, the measures, the app's pacing, replay videos) uses these two numbers, so
the tick rate is stated once.
"""

from __future__ import annotations

#: Ticks per second of the game clock.
TICK_HZ = 60
#: Seconds per tick.
DT = 1.0 / TICK_HZ
