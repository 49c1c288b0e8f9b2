# Docker Swarm: the router (zenohd with mutual TLS and roles), the coordinator as a one-shot
# service writing into a bind-mounted directory, and workers as a replicated service.
#
#   deploy/images/build.sh                                  # local images, no registry
#   deploy/zenoh/make-secrets.sh deploy/zenoh/secrets       # CA, router and role certificates
#   mkdir -p out && chmod 777 out                           # the coordinator writes as uid 10001
#   docker stack deploy -c deploy/swarm/stack.yml suspension-opt
#   docker service logs -f suspension-opt_coordinator       # progress; results in ./out
#   docker service scale suspension-opt_worker=8            # more workers, any time
#   docker stack rm suspension-opt
#
# Variables (read by `docker stack deploy`; relative paths are relative to this file):
#   OUT_DIR           results directory on the node that runs the coordinator (default ../../out)
#   SECRETS_DIR       what make-secrets.sh wrote (default ../zenoh/secrets)
#   COORDINATOR_ARGS  the coordinator's optimisation (default: the paper study, run --out /out)
#   WORKERS           initial worker replicas (default 4)
#   WORKER_THREADS    evaluation threads per worker (default 0: one per core the task may use)
#   ROUTER_REPLICAS   1 (default), or 0 to deploy without the router and start it later with
#                     `docker service scale suspension-opt_router=1` (coordinator and workers wait)
#
# Why `endpoint_mode: dnsrr` everywhere: the default mode gives each service a virtual IP behind
# the routing mesh, which IPVS (the kernel's ip_vs) load-balances; on kernels without IPVS, as on
# our CI machine, those virtual IPs never answer. With dnsrr the service name resolves to the
# tasks' own addresses, which needs nothing from the kernel; the bus has one router and each Zenoh
# client keeps one long-lived connection to it, so a virtual IP would balance nothing anyway. The
# cost: no ingress publishing. To let workers on hosts outside the swarm in, publish the router's
# port in host mode on the node that runs it (uncomment `ports` below; the router's certificate
# must then carry that host's name: make-secrets.sh DIR localhost router HOSTNAME).
#
# Images are local (suspension-opt/*:local, built by deploy/images/build.sh): on one node that is
# all; on several nodes, build (or `docker save | docker load`) them on every node, since the
# stack pulls from no registry (`docker stack deploy --resolve-image never ...` also skips the
# registry lookup and its warning that the image's digest could not be recorded). Certificates and keys are Docker secrets (never in an image): each
# service gets only its role's key, mounted for uid 10001 with mode 0400. Configuration files are
# Docker configs made from the shipped deploy/zenoh/*.json5.
version: "3.8"

services:
  router:
    image: suspension-opt/zenohd:local
    command: ["-c", "/etc/zenoh/router.json5"]
    init: true  # zenohd is not written to be PID 1: tini forwards SIGTERM to it
    read_only: true
    environment:
      RUST_LOG: ${RUST_LOG:-info,zenoh=warn}
    configs:
      - source: router_mtls
        target: /etc/zenoh/router.json5
      - source: client_mtls
        target: /etc/zenoh/client.json5
    secrets:
      - { source: ca_crt, target: ca.crt, uid: "10001", mode: 0400 }
      - { source: router_crt, target: router.crt, uid: "10001", mode: 0400 }
      - { source: router_key, target: router.key, uid: "10001", mode: 0400 }
      # The health check joins the bus as an observer, the role that may do the least.
      - { source: observer_crt, target: client.crt, uid: "10001", mode: 0400 }
      - { source: observer_key, target: client.key, uid: "10001", mode: 0400 }
    healthcheck:
      test: ["CMD", "/usr/local/bin/worker", "--probe", "--connect", "tls/localhost:7447", "--zenoh-config", "/etc/zenoh/client.json5"]
      interval: 5s
      timeout: 5s
      retries: 3
      start_period: 10s
    # ports:
    #   - { target: 7447, published: 7447, protocol: tcp, mode: host }
    networks: [bus]
    stop_grace_period: 5s
    deploy:
      endpoint_mode: dnsrr
      replicas: ${ROUTER_REPLICAS:-1}  # one router per bus: two would split it
      restart_policy: { condition: any, delay: 2s }

  coordinator:
    image: suspension-opt/coordinator:local
    command: ${COORDINATOR_ARGS:-run --out /out} --connect tls/router:7447 --zenoh-config /etc/zenoh/client.json5
    init: true
    read_only: true
    environment:
      RUST_LOG: ${RUST_LOG:-info,zenoh=error}
      # Services start in any order: wait up to 10 minutes for the router, saying so.
      COORDINATOR_WAIT_FOR_ROUTER_S: "600"
    volumes:
      - { type: bind, source: "${OUT_DIR:-../../out}", target: /out }
    configs:
      - source: client_mtls
        target: /etc/zenoh/client.json5
    secrets:
      - { source: ca_crt, target: ca.crt, uid: "10001", mode: 0400 }
      - { source: coordinator_crt, target: client.crt, uid: "10001", mode: 0400 }
      - { source: coordinator_key, target: client.key, uid: "10001", mode: 0400 }
    networks: [bus]
    # SIGTERM (docker stack rm) finishes the generation under way and writes the current front.
    stop_signal: SIGTERM
    stop_grace_period: 60s
    deploy:
      endpoint_mode: dnsrr
      replicas: 1
      restart_policy: { condition: none }  # one-shot: the task ends with the run

  worker:
    image: suspension-opt/worker:local
    command: ["--connect", "tls/router:7447", "--zenoh-config", "/etc/zenoh/client.json5", "--threads", "${WORKER_THREADS:-0}"]
    init: true
    read_only: true
    environment:
      RUST_LOG: ${RUST_LOG:-info,zenoh=error}
    configs:
      - source: client_mtls
        target: /etc/zenoh/client.json5
    secrets:
      - { source: ca_crt, target: ca.crt, uid: "10001", mode: 0400 }
      - { source: worker_crt, target: client.crt, uid: "10001", mode: 0400 }
      - { source: worker_key, target: client.key, uid: "10001", mode: 0400 }
    # No health check: a worker's only dependency is the router, and a check of it would have
    # swarm replace every worker during a router outage. A worker that dies exits and is restarted;
    # one that hangs loses its leases to their deadlines (README, "Scaling out").
    networks: [bus]
    stop_signal: SIGTERM
    stop_grace_period: 10s
    deploy:
      endpoint_mode: dnsrr
      replicas: ${WORKERS:-4}
      restart_policy: { condition: any, delay: 2s }

networks:
  bus:
    driver: overlay
    attachable: true  # lets `docker run --network suspension-opt_bus` add a worker or a probe

configs:
  router_mtls:
    file: ../zenoh/router-mtls.json5
  client_mtls:
    file: ../zenoh/client-mtls.json5

secrets:
  ca_crt:
    file: ${SECRETS_DIR:-../zenoh/secrets}/ca.crt
  router_crt:
    file: ${SECRETS_DIR:-../zenoh/secrets}/router.crt
  router_key:
    file: ${SECRETS_DIR:-../zenoh/secrets}/router.key
  coordinator_crt:
    file: ${SECRETS_DIR:-../zenoh/secrets}/coordinator.crt
  coordinator_key:
    file: ${SECRETS_DIR:-../zenoh/secrets}/coordinator.key
  worker_crt:
    file: ${SECRETS_DIR:-../zenoh/secrets}/worker.crt
  worker_key:
    file: ${SECRETS_DIR:-../zenoh/secrets}/worker.key
  observer_crt:
    file: ${SECRETS_DIR:-../zenoh/secrets}/observer.crt
  observer_key:
    file: ${SECRETS_DIR:-../zenoh/secrets}/observer.key
