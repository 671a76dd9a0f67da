# vmatch with distributed jobs: API, queue workers (scale them), Redis (broker), PostgreSQL.
#
#   docker compose up -d --build                  # http://127.0.0.1:8000, two workers
#   docker compose up -d --scale worker=4         # four workers (one per core: a fit keeps a core busy)
#   docker compose logs -f worker
#
# Everything a correct answer needs is in PostgreSQL (galleries, images, fits, jobs and their
# inputs, calibrations) or in the shared store volume (previews), so API containers are
# interchangeable: to run several, put a load balancer in front (the port below serves one).
# Redis carries only job ids; it needs no persistence (a lost message is sent again by a
# worker's reaper, VMATCH_JOB_REQUEUE_S). Set VMATCH_API_KEY in an .env file for write access
# control, and change the PostgreSQL password before exposing anything. Without an API key the
# server answers only Host names of the loopback (localhost, 127.0.0.1): to reach it by another
# name, set VMATCH_ALLOWED_HOSTS (comma-separated) or an API key.

x-vmatch-env: &vmatch-env
  VMATCH_DATABASE_URL: postgresql+psycopg://vmatch:${POSTGRES_PASSWORD:-vmatch}@postgres:5432/vmatch
  VMATCH_JOB_BACKEND: celery
  VMATCH_BROKER_URL: redis://redis:6379/0
  VMATCH_STORE_DIR: /store
  VMATCH_DATA_DIR: /data
  VMATCH_API_KEY: ${VMATCH_API_KEY:-}
  VMATCH_ALLOWED_HOSTS: ${VMATCH_ALLOWED_HOSTS:-}

x-vmatch-depends: &vmatch-depends
  postgres:
    condition: service_healthy
  redis:
    condition: service_healthy

services:
  api:
    build: .
    image: vmatch:latest
    command: ["vmatch", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment: *vmatch-env
    depends_on: *vmatch-depends
    ports:
      - "${VMATCH_PORT:-8000}:8000"
    volumes:
      - store:/store
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz')"]
      interval: 10s
      timeout: 5s
      retries: 5
    restart: unless-stopped

  worker:
    image: vmatch:latest
    build: .
    # Solo pool: one job at a time, the GL context made in this process (nothing forks).
    command: ["vmatch", "worker"]
    environment: *vmatch-env
    depends_on: *vmatch-depends
    volumes:
      - store:/store
    # SIGTERM gives the job in hand back between two images; give it time for one image.
    stop_grace_period: 60s
    restart: unless-stopped
    deploy:
      replicas: 2

  redis:
    image: redis:7
    command: ["redis-server", "--save", "", "--appendonly", "no"]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: vmatch
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-vmatch}
      POSTGRES_DB: vmatch
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U vmatch -d vmatch"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

volumes:
  store:
  pgdata:
