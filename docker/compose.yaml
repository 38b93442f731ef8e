# The testbed as one container per node, on a udp_multicast bus over this project's compose
# network: runs anywhere Docker does (Docker Desktop, CI runners). From the repository root:
#
#   mkdir -p runs && docker compose -f docker/compose.yaml up
#
# On a Linux host with vcan, add docker/compose.vcan.yaml for a real SocketCAN bus (vcan0)
# that candump and the other can-utils see. The run is chosen by environment variables, or
# by a docker/.env file: RBS_SCENARIO (profile1), RBS_DURATION (the scenario's), RBS_FAULTS
# (none; e.g. "F9:onset=30 F12"), RBS_REALTIME (1: real time), RBS_PORT (43113).
# The scheduler writes the run folder to runs/SCENARIO, the logger the bus to runs/bus.blf.

x-node: &node
  image: rbs-testbed
  build:
    context: ..
    dockerfile: docker/Dockerfile
  # the user who owns runs/ on the host (set RBS_UID and RBS_GID if that is not 1000)
  user: "${RBS_UID:-1000}:${RBS_GID:-1000}"
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  environment:
    RBS_SCENARIO: ${RBS_SCENARIO:-profile1}
    RBS_DURATION: ${RBS_DURATION:-}
    RBS_FAULTS: ${RBS_FAULTS:-}
    RBS_REALTIME: ${RBS_REALTIME:-1}
    RBS_PORT: ${RBS_PORT:-43113}
    RBS_BUS: udp_multicast
  volumes:
    - ../runs:/srv/rbs/runs

services:
  # the lockstep's clock: waits for the eight nodes below, steps them, hosts the recorder of
  # signals.parquet and ends every node at the last tick
  scheduler:
    <<: *node
    command: rbs run --nodes external
    depends_on: [logger, monitor]
  driver:
    <<: *node
    command: rbs node driver
  ptc:
    <<: *node
    command: rbs node ptc
  bcu:
    <<: *node
    command: rbs node bcu
  engine_ecu:
    <<: *node
    command: rbs node engine_ecu
  motor1_cu:
    <<: *node
    command: rbs node motor1_cu
  motor2_cu:
    <<: *node
    command: rbs node motor2_cu
  brake_cu:
    <<: *node
    command: rbs node brake_cu
  plant:
    <<: *node
    command: rbs node plant
  # attached to the live bus as a tester would be, on the run's own clock: alarms in the
  # service's log; it ends with the run
  monitor:
    <<: *node
    command: rbs monitor
  # the bus to a BLF trace, stamped with the run's time, whole once the run ends (or at
  # docker stop)
  logger:
    <<: *node
    command: rbs dump --log runs/bus.blf
