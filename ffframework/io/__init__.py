"""Files a job writes; imports nothing else of ffframework.

Atomic writes (:mod:`.atomic`), output folders and seeding (:mod:`.job`) and markdown
tables of results (:mod:`.tables`).
"""
