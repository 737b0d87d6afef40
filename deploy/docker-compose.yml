# The Dyad platform, one container per service, with health checks.
#   docker-compose -f deploy/docker-compose.yml up -d --build
# Every service shares the data volume: records.db, tasks.db, gait.db, the token store
# (tokens.tsv, hashes only) and the service token the containers call each other with.
# `init` creates the service token and a first admin token once, before anything serves.
# Addresses and limits come from the environment (DYAD_*), never secrets from flags.
# TLS, optional (deploy/README.md, "TLS"): put ca.pem, service.pem and service.key in
# deploy/tls/, then uncomment the x-tls block, the second volumes line of x-dyad (and
# comment out the first), and `<<: *tls` in each service's environment.
#
# The stores on PostgreSQL: the `postgres` profile (deploy/README.md, "The stores on
# PostgreSQL"). Each store reads its database URL from a file, a compose secret chosen by
# variable substitution: by default deploy/sqlite/<store>-url (a SQLite path in the data
# volume); deploy/postgres.env points them at deploy/secrets/<store>-url (made by hand, never
# committed) and switches the profile on, which adds the `postgres` and `comms-worker`
# services:
#   docker-compose -f deploy/docker-compose.yml --env-file deploy/postgres.env up -d --scale comms-worker=3
# The stores wait for the database themselves (bounded, logging each try): depends_on cannot
# name a service of a profile that may be off.
# Replicas: `--scale device-sim=N`, `assessment=N`, `gait=N`, `task-library=N`, then
# `restart gateway` so that it resolves every container's address.
version: "3.9"

# x-tls: &tls
#   DYAD_TLS_CERT: /etc/dyad/tls/service.pem
#   DYAD_TLS_KEY: /etc/dyad/tls/service.key
#   DYAD_TLS_CA: /etc/dyad/tls/ca.pem
#   DYAD_TLS_SERVER_NAME: dyad.internal
#   DYAD_TLS_CLIENT_CA: /etc/dyad/tls/ca.pem   # mutual TLS between the services

x-dyad: &dyad
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  image: ${DYAD_IMAGE:-dyad:latest}
  restart: unless-stopped
  volumes: ["dyad-data:/var/lib/dyad"]
  # volumes: ["dyad-data:/var/lib/dyad", "./tls:/etc/dyad/tls:ro"]
  depends_on:
    init: { condition: service_completed_successfully }

x-health: &health
  interval: 5s
  timeout: 5s
  retries: 12
  start_period: 5s

services:
  init:
    image: ${DYAD_IMAGE:-dyad:latest}
    command: ["token", "init"]
    volumes: ["dyad-data:/var/lib/dyad"]
    restart: "no"

  gateway:
    <<: *dyad
    command: ["serve", "gateway"]
    environment:
      # <<: *tls
      DYAD_ADDR: 0.0.0.0:50051
      DYAD_DEVICE_ADDR: device-sim:50052
      DYAD_RECORDS_ADDR: records:50053
      DYAD_ASSESSMENT_ADDR: assessment:50054
      # Served on the gateway's port as pass-throughs, balanced over the replicas.
      DYAD_GAIT_ADDR: gait:50057
      DYAD_TASKS_ADDR: task-library:50056
    ports: ["50051:50051"]
    depends_on:
      init: { condition: service_completed_successfully }
      device-sim: { condition: service_healthy }
      records: { condition: service_healthy }
      assessment: { condition: service_healthy }
      gait: { condition: service_healthy }
      task-library: { condition: service_healthy }
    healthcheck:
      <<: *health
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:50051"]

  device-sim:
    <<: *dyad
    command: ["serve", "device-sim"]
    environment:
      # <<: *tls
      DYAD_ADDR: 0.0.0.0:50052
    healthcheck:
      <<: *health
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:50052"]

  records:
    <<: *dyad
    command: ["serve", "records", "--database-url-file", "/run/secrets/records-url"]
    secrets: [records-url]
    environment:
      # <<: *tls
      DYAD_ADDR: 0.0.0.0:50053
    healthcheck:
      <<: *health
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:50053"]

  assessment:
    <<: *dyad
    command: ["serve", "assessment"]
    environment:
      # <<: *tls
      DYAD_ADDR: 0.0.0.0:50054
      DYAD_RECORDS_ADDR: records:50053
    depends_on:
      init: { condition: service_completed_successfully }
      records: { condition: service_healthy }
    healthcheck:
      <<: *health
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:50054"]

  comms-trainer:
    <<: *dyad
    command: ["serve", "comms-trainer", "--database-url-file", "/run/secrets/comms-url"]
    secrets: [comms-url]
    environment:
      # <<: *tls
      DYAD_ADDR: 0.0.0.0:50055
      # 1 with the postgres profile: the trainer queues runs, comms-worker containers train.
      DYAD_COMMS_EXTERNAL_WORKERS: ${DYAD_COMMS_EXTERNAL_WORKERS:-0}
    healthcheck:
      <<: *health
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:50055"]

  task-library:
    <<: *dyad
    command: ["serve", "task-library", "--database-url-file", "/run/secrets/tasks-url"]
    secrets: [tasks-url]
    environment:
      # <<: *tls
      DYAD_ADDR: 0.0.0.0:50056
    healthcheck:
      <<: *health
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:50056"]

  gait:
    <<: *dyad
    command: ["serve", "gait", "--database-url-file", "/run/secrets/gait-url"]
    secrets: [gait-url]
    environment:
      # <<: *tls
      DYAD_ADDR: 0.0.0.0:50057
    healthcheck:
      <<: *health
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:50057"]

  # The `postgres` profile: the database of records, the task library, gait and the
  # trainer's job store (one database each; postgres-init.sql creates them on a new volume).
  postgres:
    profiles: [postgres]
    image: ${DYAD_POSTGRES_IMAGE:-postgres:16}
    restart: unless-stopped
    environment:
      POSTGRES_USER: dyad
      POSTGRES_DB: records
      POSTGRES_PASSWORD_FILE: /run/secrets/pg-password
    secrets: [pg-password]
    volumes:
      - "pg-data:/var/lib/postgresql/data"
      - "./postgres-init.sql:/docker-entrypoint-initdb.d/10-dyad.sql:ro"
    healthcheck:
      <<: *health
      test: ["CMD", "pg_isready", "-U", "dyad", "-d", "records"]

  # Trainer workers (the `postgres` profile): `--scale comms-worker=N`; each claims runs
  # from the shared job store and is named by its container's hostname.
  comms-worker:
    profiles: [postgres]
    image: ${DYAD_IMAGE:-dyad:latest}
    restart: unless-stopped
    command: ["comms", "worker", "--database-url-file", "/run/secrets/comms-url"]
    environment:
      DYAD_DATA_DIR: /var/lib/dyad
    volumes: ["dyad-data:/var/lib/dyad"]
    secrets: [comms-url]
    depends_on:
      comms-trainer: { condition: service_healthy }

# The stores' database URLs, one file each: SQLite paths in the data volume by default;
# deploy/postgres.env names the PostgreSQL ones.
secrets:
  records-url:
    file: ${DYAD_RECORDS_URL_FILE:-./sqlite/records-url}
  tasks-url:
    file: ${DYAD_TASKS_URL_FILE:-./sqlite/tasks-url}
  gait-url:
    file: ${DYAD_GAIT_URL_FILE:-./sqlite/gait-url}
  comms-url:
    file: ${DYAD_COMMS_URL_FILE:-./sqlite/comms-url}
  pg-password:
    file: ${DYAD_PG_PASSWORD_FILE:-./secrets/pg-password}

volumes:
  dyad-data:
  pg-data:
