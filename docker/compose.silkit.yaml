# Vector SIL Kit variant: the bus is a SIL Kit CAN network, every node a participant of its
# own in its own container, stepped in SIL Kit's virtual time; a registry container of its
# own. From the repository root:
#
#   docker compose -f docker/compose.yaml -f docker/compose.silkit.yaml up
#
# The scheduler is the run's participant `rbs` (the system controller's part, the logger of
# signals.parquet); the monitor and the logger follow the run on SIL Kit as listeners. The
# registry is on port 8500 of the compose network (RBS_REGISTRY_PORT publishes it on the
# host, for Vector's sil-kit-monitor or CANoe: `rbs silkit monitor --registry
# silkit://localhost:8500`). RBS_PARTICIPANTS groups the nodes (each: one a container).

x-silkit: &silkit
  environment:
    RBS_BUS: silkit
    RBS_REGISTRY: silkit://registry:8500
    RBS_PARTICIPANTS: ${RBS_PARTICIPANTS:-each}
  depends_on: [registry]

services:
  registry:
    image: rbs-testbed
    build:
      context: ..
      dockerfile: docker/Dockerfile
    user: "${RBS_UID:-1000}:${RBS_GID:-1000}"
    cap_drop: [ALL]
    security_opt: ["no-new-privileges:true"]
    command: rbs silkit registry --registry silkit://0.0.0.0:8500 --once
    ports: ["127.0.0.1:${RBS_REGISTRY_PORT:-8500}:8500"]
  scheduler:
    <<: *silkit
    depends_on: [registry, logger, monitor]
  driver: *silkit
  ptc: *silkit
  bcu: *silkit
  engine_ecu: *silkit
  motor1_cu: *silkit
  motor2_cu: *silkit
  brake_cu: *silkit
  plant: *silkit
  monitor: *silkit
  logger: *silkit
