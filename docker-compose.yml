# The router, the coordinator and scalable workers. Images are built locally (no registry):
#   deploy/images/build.sh
#   docker-compose up --scale worker=4        # results in ./out
#   docker-compose down
# COORDINATOR_ARGS replaces the coordinator's optimisation (default: the paper study).
# The router has no authentication here, so its port is published on 127.0.0.1 only: to let
# workers on other hosts in, use the secured variant (mutual TLS and roles), README "Security":
#   deploy/zenoh/make-secrets.sh deploy/zenoh/secrets
#   docker-compose -f docker-compose.yml -f docker-compose.secure.yml up --scale worker=4
version: "2.4"

services:
  router:
    image: suspension-opt/zenohd:local
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes:
      - ./deploy/zenoh/router.json5:/etc/zenoh/router.json5:ro
    ports:
      - "${ROUTER_PUBLISH:-127.0.0.1:7447}:7447"
    healthcheck:
      test: ["CMD", "/usr/local/bin/worker", "--probe", "--connect", "tcp/127.0.0.1:7447"]
      interval: 2s
      timeout: 5s
      retries: 15
    stop_grace_period: 5s

  coordinator:
    image: suspension-opt/coordinator:local
    command: ${COORDINATOR_ARGS:-run --connect tcp/router:7447 --out /out}
    environment:
      RUST_LOG: ${RUST_LOG:-info,zenoh=error}
    volumes:
      - ${OUT_DIR:-./out}:/out
    depends_on:
      router:
        condition: service_healthy
    stop_signal: SIGINT
    stop_grace_period: 20s

  worker:
    image: suspension-opt/worker:local
    command: ["--connect", "tcp/router:7447"]
    environment:
      RUST_LOG: ${RUST_LOG:-info,zenoh=error}
    depends_on:
      router:
        condition: service_healthy
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "/usr/local/bin/worker", "--probe", "--connect", "tcp/router:7447"]
      interval: 5s
      timeout: 5s
      retries: 3
    stop_signal: SIGTERM
    stop_grace_period: 10s
