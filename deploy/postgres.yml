# Records on PostgreSQL (issue 14): an override of docker-compose.yml.
#   printf '%s\n' "$(openssl rand -hex 16)" > deploy/secrets/pg-password
#   printf 'postgres://dyad:%s@postgres:5432/records\n' "$(cat deploy/secrets/pg-password)" > deploy/secrets/records-url
#   docker-compose -f deploy/docker-compose.yml -f deploy/postgres.yml up -d
# The password and the URL are files (compose secrets), never flags or committed values;
# records reads its URL with --database-url-file and migrates the database itself
# (migrations/records-postgres, under an advisory lock).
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
    volumes: ["pg-data:/var/lib/postgresql/data"]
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

secrets:
  pg-password:
    file: ./secrets/pg-password
  records-url:
    file: ./secrets/records-url

volumes:
  pg-data:
