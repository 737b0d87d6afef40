# The compose test's override: every container on the host's network, listening on loopback
# only (28051-28057, below Linux's ephemeral range 32768-60999, so no outgoing connection
# of the host can hold one of them), so the test sends nothing to any other address.
version: "3.9"
services:
  gateway:
    network_mode: host
    ports: []
    environment:
      DYAD_ADDR: 127.0.0.1:28051
      DYAD_DEVICE_ADDR: 127.0.0.1:28052
      DYAD_RECORDS_ADDR: 127.0.0.1:28053
      DYAD_ASSESSMENT_ADDR: 127.0.0.1:28054
      DYAD_GAIT_ADDR: 127.0.0.1:28057
      DYAD_TASKS_ADDR: 127.0.0.1:28056
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:28051"]
  device-sim:
    network_mode: host
    environment:
      DYAD_ADDR: 127.0.0.1:28052
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:28052"]
  records:
    network_mode: host
    environment:
      DYAD_ADDR: 127.0.0.1:28053
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:28053"]
  assessment:
    network_mode: host
    environment:
      DYAD_ADDR: 127.0.0.1:28054
      DYAD_RECORDS_ADDR: 127.0.0.1:28053
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:28054"]
  comms-trainer:
    network_mode: host
    environment:
      DYAD_ADDR: 127.0.0.1:28055
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:28055"]
  task-library:
    network_mode: host
    environment:
      DYAD_ADDR: 127.0.0.1:28056
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:28056"]
  gait:
    network_mode: host
    environment:
      DYAD_ADDR: 127.0.0.1:28057
    healthcheck:
      test: ["CMD", "dyad", "healthcheck", "--addr", "127.0.0.1:28057"]
  init:
    network_mode: none
