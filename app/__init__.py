"""ecoplan's web service: a thin FastAPI layer over :mod:`solvers` (see ``docs/service.md``)."""
