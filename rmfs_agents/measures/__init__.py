"""What a run is measured by.

The KPIs (:mod:`.metrics`), the makespan lower bound (:mod:`.bound`) and the plain-words account of a
tick (:mod:`.explain`).
"""
