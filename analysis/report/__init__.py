"""Statistics of recorded data (``soclab report``; docs/design.md §7): crashes by level and
agent kind, probe ratings against model SoC (:mod:`.recorded`), and the end-of-trial
ratings of study runs, people beside the model (:mod:`.study`).
"""
