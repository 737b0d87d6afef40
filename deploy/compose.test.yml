# The compose test's override: every container on the host's network, listening on loopback
# only (58051-58057), so the test sends nothing to any other address.
version: "3.9"
services:
  gateway:
    network_mode: host
    ports: []
    environment:
      DYAD_ADDR: 127.0.0.1:58051
      DYAD_DEVICE_ADDR: 127.0.0.1:58052
      DYAD_RECORDS_ADDR: 127.0.0.1:58053
      DYAD_ASSESSMENT_ADDR: 127.0.0.1:58054
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:58051"]
  device-sim:
    network_mode: host
    environment:
      DYAD_ADDR: 127.0.0.1:58052
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:58052"]
  records:
    network_mode: host
    environment:
      DYAD_ADDR: 127.0.0.1:58053
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:58053"]
  assessment:
    network_mode: host
    environment:
      DYAD_ADDR: 127.0.0.1:58054
      DYAD_RECORDS_ADDR: 127.0.0.1:58053
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:58054"]
  comms-trainer:
    network_mode: host
    environment:
      DYAD_ADDR: 127.0.0.1:58055
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:58055"]
  task-library:
    network_mode: host
    environment:
      DYAD_ADDR: 127.0.0.1:58056
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:58056"]
  gait:
    network_mode: host
    environment:
      DYAD_ADDR: 127.0.0.1:58057
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:58057"]
  init:
    network_mode: none
