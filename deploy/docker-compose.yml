# The Dyad platform, one container per service, with health checks.
#   docker-compose -f deploy/docker-compose.yml up -d --build
# Every service shares the data volume: records.db, tasks.db, gait.db, the token store
# (tokens.tsv, hashes only) and the service token the containers call each other with.
# `init` creates the service token and a first admin token once, before anything serves.
# Addresses and limits come from the environment (DYAD_*), never secrets from flags.
# TLS, optional (deploy/README.md, "TLS"): put ca.pem, service.pem and service.key in
# deploy/tls/, then uncomment the x-tls block, the second volumes line of x-dyad (and
# comment out the first), and `<<: *tls` in each service's environment.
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
    ports: ["50051:50051"]
    depends_on:
      init: { condition: service_completed_successfully }
      device-sim: { condition: service_healthy }
      records: { condition: service_healthy }
      assessment: { condition: service_healthy }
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
    command: ["serve", "records"]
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
    command: ["serve", "comms-trainer"]
    environment:
      # <<: *tls
      DYAD_ADDR: 0.0.0.0:50055
    healthcheck:
      <<: *health
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:50055"]

  task-library:
    <<: *dyad
    command: ["serve", "task-library"]
    environment:
      # <<: *tls
      DYAD_ADDR: 0.0.0.0:50056
    healthcheck:
      <<: *health
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:50056"]

  gait:
    <<: *dyad
    command: ["serve", "gait"]
    environment:
      # <<: *tls
      DYAD_ADDR: 0.0.0.0:50057
    healthcheck:
      <<: *health
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:50057"]

volumes:
  dyad-data:
