"""Parameter and model recovery (docs/design.md §7): synthetic participants with known
parameters through the fit pipeline (:mod:`.run`), the statistics it reports
(:mod:`.stats`) and the rating parameters beside K and the threshold (:mod:`.ratings`).
"""
