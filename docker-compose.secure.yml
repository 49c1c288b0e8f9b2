# The secured bus: mutual TLS (a client without a certificate of the bus's CA cannot connect) and
# roles enforced by the router (deploy/zenoh/router-mtls.json5: a worker may only ask for work,
# announce itself and watch status; only the coordinator may serve a run). Over docker-compose.yml:
#   deploy/zenoh/make-secrets.sh deploy/zenoh/secrets
#   docker-compose -f docker-compose.yml -f docker-compose.secure.yml up --scale worker=4
# Publish the router's port to other hosts with ROUTER_PUBLISH=0.0.0.0:7447 (docker-compose.yml
# binds 127.0.0.1 by default): workers there connect with tls/ROUTER_HOST:7447, ca.crt and
# worker.crt/.key (README, "Security").
# SECRETS_DIR (default ./deploy/zenoh/secrets) is mounted as each container's /run/secrets, one
# file at a time, so each holds only its own role's key.
version: "2.4"

services:
  router:
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes:
      - ./deploy/zenoh/router-mtls.json5:/etc/zenoh/router.json5:ro
      - ./deploy/zenoh/client-mtls.json5:/etc/zenoh/client.json5:ro
      - ${SECRETS_DIR:-./deploy/zenoh/secrets}/ca.crt:/run/secrets/ca.crt:ro
      - ${SECRETS_DIR:-./deploy/zenoh/secrets}/router.crt:/run/secrets/router.crt:ro
      - ${SECRETS_DIR:-./deploy/zenoh/secrets}/router.key:/run/secrets/router.key:ro
      # The health check probes as an observer (the least a client may do).
      - ${SECRETS_DIR:-./deploy/zenoh/secrets}/observer.crt:/run/secrets/client.crt:ro
      - ${SECRETS_DIR:-./deploy/zenoh/secrets}/observer.key:/run/secrets/client.key:ro
    healthcheck:
      test: ["CMD", "/usr/local/bin/worker", "--probe", "--connect", "tls/router:7447", "--zenoh-config", "/etc/zenoh/client.json5"]

  coordinator:
    command: ${COORDINATOR_ARGS:-run --out /out} --connect tls/router:7447 --zenoh-config /etc/zenoh/client.json5
    volumes:
      - ./deploy/zenoh/client-mtls.json5:/etc/zenoh/client.json5:ro
      - ${SECRETS_DIR:-./deploy/zenoh/secrets}/ca.crt:/run/secrets/ca.crt:ro
      - ${SECRETS_DIR:-./deploy/zenoh/secrets}/coordinator.crt:/run/secrets/client.crt:ro
      - ${SECRETS_DIR:-./deploy/zenoh/secrets}/coordinator.key:/run/secrets/client.key:ro

  worker:
    command: ["--connect", "tls/router:7447", "--zenoh-config", "/etc/zenoh/client.json5"]
    volumes:
      - ./deploy/zenoh/client-mtls.json5:/etc/zenoh/client.json5:ro
      - ${SECRETS_DIR:-./deploy/zenoh/secrets}/ca.crt:/run/secrets/ca.crt:ro
      - ${SECRETS_DIR:-./deploy/zenoh/secrets}/worker.crt:/run/secrets/client.crt:ro
      - ${SECRETS_DIR:-./deploy/zenoh/secrets}/worker.key:/run/secrets/client.key:ro
    healthcheck:
      test: ["CMD", "/usr/local/bin/worker", "--probe", "--connect", "tls/router:7447", "--zenoh-config", "/etc/zenoh/client.json5"]
