"""Replay of recorded runs (docs/design.md §7): loading a run and its level
(:mod:`.recorded`), exact re-simulation (:mod:`.verify`), the model on the same run and
shadow replay (:mod:`.shadow`), and drawing a run to frames or a video (:mod:`.render`).
"""
