"""The paper's simulation study (Kahl et al. 2021, §4; docs/design.md §4.4): the design
(:mod:`.constants`, :mod:`.conditions`), the grid run (:mod:`.run`), the database
(:mod:`.record`), tables and claim tests (:mod:`.tables`, :mod:`.stats`), figures
(:mod:`.figures`) and ``report.md`` (:mod:`.report`, :mod:`.report_sections`).
"""
