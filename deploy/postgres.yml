# The stores on PostgreSQL (issue 14): an override of docker-compose.yml.
#   mkdir -p deploy/secrets
#   printf '%s\n' "$(openssl rand -hex 16)" > deploy/secrets/pg-password
#   for db in records tasks gait comms; do
#     printf 'postgres://dyad:%s@postgres:5432/%s\n' "$(cat deploy/secrets/pg-password)" $db > deploy/secrets/$db-url
#   done
#   docker-compose -f deploy/docker-compose.yml -f deploy/postgres.yml up -d --scale comms-worker=3
# Records, the task library, gait and the comms trainer's job store each get a database of
# their own (postgres-init.sql creates them on a fresh volume); the trainer only queues runs
# and the comms-worker containers (any number) train them, claiming runs with FOR UPDATE SKIP
# LOCKED and sharing checkpoints through the data volume. The password and the URLs are files
# (compose secrets), never flags or committed values; every service reads its URL with
# --database-url-file and migrates its database itself (under an advisory lock).
# Why an override file and not a compose profile: a profile only switches services on or off,
# it cannot change the command and secrets of records, task-library, gait and comms-trainer.
version: "3.9"

services:
  postgres:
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
      test: ["CMD", "pg_isready", "-U", "dyad", "-d", "records"]
      interval: 5s
      timeout: 5s
      retries: 12

  records:
    command: ["serve", "records", "--database-url-file", "/run/secrets/records-url"]
    secrets: [records-url]
    depends_on:
      init: { condition: service_completed_successfully }
      postgres: { condition: service_healthy }

  task-library:
    command: ["serve", "task-library", "--database-url-file", "/run/secrets/tasks-url"]
    secrets: [tasks-url]
    depends_on:
      init: { condition: service_completed_successfully }
      postgres: { condition: service_healthy }

  gait:
    command: ["serve", "gait", "--database-url-file", "/run/secrets/gait-url"]
    secrets: [gait-url]
    depends_on:
      init: { condition: service_completed_successfully }
      postgres: { condition: service_healthy }

  comms-trainer:
    command: ["serve", "comms-trainer", "--database-url-file", "/run/secrets/comms-url"]
    environment:
      DYAD_COMMS_EXTERNAL_WORKERS: "1"
    secrets: [comms-url]
    depends_on:
      init: { condition: service_completed_successfully }
      postgres: { condition: service_healthy }

  # Trainer workers: `--scale comms-worker=N`; each is named by its container's hostname.
  comms-worker:
    image: ${DYAD_IMAGE:-dyad:latest}
    restart: unless-stopped
    command: ["comms", "worker", "--database-url-file", "/run/secrets/comms-url"]
    environment:
      DYAD_DATA_DIR: /var/lib/dyad
    volumes: ["dyad-data:/var/lib/dyad"]
    secrets: [comms-url]
    depends_on:
      comms-trainer: { condition: service_healthy }

secrets:
  pg-password:
    file: ./secrets/pg-password
  records-url:
    file: ./secrets/records-url
  tasks-url:
    file: ./secrets/tasks-url
  gait-url:
    file: ./secrets/gait-url
  comms-url:
    file: ./secrets/comms-url

volumes:
  pg-data:
