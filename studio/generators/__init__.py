"""Generators of FDP sets, each with its typed provenance (:mod:`.provenance`):
random faces (:mod:`.random`), the identikit (:mod:`.identikit`), caricatures
(:mod:`.caricature`), faces from photos (:mod:`.photo`) and crowds (:mod:`.crowd`)."""
