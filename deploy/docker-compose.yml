# One container per service, each on its conventional port, with health checks.
# docker compose -f deploy/docker-compose.yml up --build
x-dyad: &dyad
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  image: dyad:latest
  restart: unless-stopped

services:
  gateway:
    <<: *dyad
    command: ["serve", "gateway", "--addr", "0.0.0.0:50051"]
    environment:
      DYAD_DEVICE_ADDR: device-sim:50052
      DYAD_RECORDS_ADDR: records:50053
      DYAD_ASSESSMENT_ADDR: assessment:50054
    ports: ["50051:50051"]
    depends_on:
      device-sim: { condition: service_healthy }
      records: { condition: service_healthy }
      assessment: { condition: service_healthy }
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:50051"]
      interval: 10s
      timeout: 5s
      retries: 5
  device-sim:
    <<: *dyad
    command: ["serve", "device-sim", "--addr", "0.0.0.0:50052"]
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:50052"]
      interval: 10s
  records:
    <<: *dyad
    command: ["serve", "records", "--addr", "0.0.0.0:50053"]
    volumes: ["records-data:/var/lib/dyad"]
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:50053"]
      interval: 10s
  assessment:
    <<: *dyad
    command: ["serve", "assessment", "--addr", "0.0.0.0:50054"]
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:50054"]
      interval: 10s
  comms-trainer:
    <<: *dyad
    command: ["serve", "comms-trainer", "--addr", "0.0.0.0:50055"]
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:50055"]
      interval: 10s
  task-library:
    <<: *dyad
    command: ["serve", "task-library", "--addr", "0.0.0.0:50056"]
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:50056"]
      interval: 10s
  gait:
    <<: *dyad
    command: ["serve", "gait", "--addr", "0.0.0.0:50057"]
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:50057"]
      interval: 10s

volumes:
  records-data:
