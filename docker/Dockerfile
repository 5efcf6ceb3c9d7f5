# ecoplan API (and Dask worker) image: slim, non-root. Build from the repository root:
#   docker build -f docker/Dockerfile -t ecoplan .
FROM python:3.11-slim AS base

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /srv/ecoplan

# gcc: path following compiles its CasADi stage function to C once per vehicle (4.5 ms a step
# against 11.6 ms interpreted); without a compiler it falls back to CasADi's interpreter.
RUN apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev \
    && rm -rf /var/lib/apt/lists/*

# Dependencies first (the exact pins of requirements.lock), so code changes do not reinstall them.
COPY requirements.lock ./
RUN pip install -r requirements.lock

COPY pyproject.toml README.md ./
COPY solvers ./solvers
COPY app ./app
COPY openapi ./openapi
RUN pip install --no-deps --no-build-isolation . \
    && useradd --system --uid 10001 --home-dir /srv/ecoplan --shell /usr/sbin/nologin ecoplan \
    && mkdir -p /var/lib/ecoplan /srv/ecoplan/.numba-cache /srv/ecoplan/.cache \
    && chown ecoplan /var/lib/ecoplan /srv/ecoplan/.numba-cache /srv/ecoplan/.cache

USER ecoplan

# Numba compiles the evaluation, DP and closed-form kernels on first use (10-20 s); compile them
# once here into a cache the non-root user can write, so no worker pays it on its first request.
ENV NUMBA_CACHE_DIR=/srv/ecoplan/.numba-cache
RUN python -c "import solvers as sv; c = sv.load_cycle('ece15'); \
p = sv.PlanningProblem(sv.load_preset('compact-ev'), sv.route_from_cycle(c), \
reference_time_s=tuple(c.time_s), reference_speed_mps=tuple(c.speed_mps)); \
[sv.plan(p, n) for n in ('analytical', 'dp')]"
# The same for path following's compiled stage function of the preset that has a chassis (into
# ~/.cache/ecoplan/casadi; other vehicles compile on their first plan, 5-30 s).
RUN python -c "import math, solvers as sv; from solvers.tracks import Corner, build_test_track; \
t = build_test_track((Corner(50.0, math.radians(60), False),), straight_m=20.0); \
sv.plan(sv.PlanningProblem(sv.load_preset('sports-ev-4wd'), t.route, \
sv.Preferences(max_accel_mps2=3.0, max_decel_mps2=3.0)), 'mpc', {'mode': 'path_following'})"

ENV ECOPLAN_HOST=0.0.0.0 \
    ECOPLAN_PORT=8000 \
    ECOPLAN_DATA_DIR=/var/lib/ecoplan

EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=3s --start-period=20s \
    CMD python -c "import urllib.request,sys; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/readyz').status != 200)"

CMD ["ecoplan", "serve"]
