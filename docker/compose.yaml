# api + PostgreSQL + a Dask scheduler + 2 Dask workers. From the repository root:
#   docker compose -f docker/compose.yaml up --build
# The API is then on http://127.0.0.1:8000 (docs at /docs). Settings: docs/service.md.
name: ecoplan

x-image: &image
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: ecoplan:latest

services:
  api:
    <<: *image
    depends_on:
      postgres:
        condition: service_healthy
      scheduler:
        condition: service_started
    environment:
      ECOPLAN_ENVIRONMENT: development  # production refuses to start without API keys
      ECOPLAN_DATABASE_URL: postgresql+psycopg://ecoplan:ecoplan@postgres:5432/ecoplan
      ECOPLAN_EXECUTOR: dask://scheduler:8786
      ECOPLAN_QUEUE_SIZE: "64"
      ECOPLAN_SYNC_TIMEOUT_S: "30"
      ECOPLAN_JOB_TIME_LIMIT_S: "600"
      ECOPLAN_API_KEYS: ""  # e.g. "tenant-a:long-random-key-1,tenant-b:long-random-key-2"
      ECOPLAN_LOG_LEVEL: info
    ports:
      - "127.0.0.1:8000:8000"

  postgres:
    image: postgres:16-alpine
    environment:
      POSTGRES_USER: ecoplan
      POSTGRES_PASSWORD: ecoplan
      POSTGRES_DB: ecoplan
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U ecoplan -d ecoplan"]
      interval: 5s
      timeout: 3s
      retries: 20

  scheduler:
    <<: *image
    command: ["dask", "scheduler", "--port", "8786", "--dashboard-address", ":8787"]
    environment:
      # A task whose worker died runs once more on another (as on the local pool); a planner that
      # kills that one too fails its job instead of taking down worker after worker.
      DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES: "1"

  # Cost classes (docs/service.md, ECOPLAN_FAST_WORKERS): worker-1 takes only fast work (analytical
  # plans, simulate), worker-2 both, so a cheap request never waits behind a DP or MPC run.
  worker-1: &worker
    <<: *image
    depends_on: [scheduler]
    command: ["dask", "worker", "tcp://scheduler:8786", "--nworkers", "1", "--nthreads", "1", "--name", "worker-1",
              "--resources", "fast=1"]

  worker-2:
    <<: *worker
    command: ["dask", "worker", "tcp://scheduler:8786", "--nworkers", "1", "--nthreads", "1", "--name", "worker-2",
              "--resources", "fast=1,slow=1"]

volumes:
  pgdata:
