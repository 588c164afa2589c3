# PostgreSQL, three SALM replicas and HAProxy in front of them (docs/deploy.md).
#   docker compose -f deploy/compose.yaml up --build
# Robots and curl talk to HAProxy on port 8080; each replica is also reachable on its own port
# (8081-8083) for debugging. Written to be read and reviewed: no Docker engine runs where this
# project is developed, so it has not been started there (the same setup without containers is
# what tests/failover.rs runs in CI).

x-replica: &replica
  build: ..
  depends_on:
    postgres:
      condition: service_healthy
  environment: &replica-env
    # The password comes from PGPASSWORD, never the URL (the URL is logged, masked).
    SALM_DB: postgres://salm@postgres:5432/salm
    PGPASSWORD: salm
    SALM_BIND: 0.0.0.0:8080
    RUST_LOG: info
  # No volume: every replica keeps its memory in PostgreSQL.
  command: ["serve"]
  restart: unless-stopped

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: salm
      POSTGRES_PASSWORD: salm
      POSTGRES_DB: salm
    volumes:
      - salm-pg:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "salm"]
      interval: 2s
      retries: 15

  salm1:
    <<: *replica
    environment:
      <<: *replica-env
      # Where the other replicas reach this one for a handover, and redirects point.
      SALM_REPLICA_URL: http://salm1:8080
    ports: ["8081:8080"]
  salm2:
    <<: *replica
    environment:
      <<: *replica-env
      SALM_REPLICA_URL: http://salm2:8080
    ports: ["8082:8080"]
  salm3:
    <<: *replica
    environment:
      <<: *replica-env
      SALM_REPLICA_URL: http://salm3:8080
    ports: ["8083:8080"]

  haproxy:
    image: haproxy:2.6
    depends_on: [salm1, salm2, salm3]
    volumes:
      - ./haproxy.cfg:/usr/local/etc/haproxy/haproxy.cfg:ro
    ports: ["8080:8080"]

volumes:
  salm-pg:
