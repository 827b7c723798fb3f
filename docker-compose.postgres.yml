# Strider on PostgreSQL: one database, two server instances on it, and three simulated
# responders whose agents know both instances (each moves to the other when one fails, in
# the same session). The images build the binaries themselves, as in docker-compose.yml:
#
#   docker compose -f docker-compose.postgres.yml up --build
#
# Everything goes over HTTPS, with a throwaway authority the `certs` job makes (see
# docker-compose.yml). The dashboards are on https://127.0.0.1:8080/ and
# https://127.0.0.1:8081/ (either shows every responder live). `docker compose -f docker-compose.postgres.yml kill server-a` and
# the agents go on through server-b; `start server-a` and it catches up from the database.
# The secrets here are demo values: set your own (`openssl rand -hex 16`) in a `.env` file beside
# this one (STRIDER_PG_PASSWORD=..., STRIDER_COMMANDER_TOKEN=..., ...).
services:
  postgres:
    image: postgres:15-bookworm
    environment:
      POSTGRES_USER: "strider"
      POSTGRES_PASSWORD: "${STRIDER_PG_PASSWORD:-demo-postgres-secret}"
      POSTGRES_DB: "strider"
    volumes:
      - strider-pg:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "strider", "-d", "strider"]
      interval: 2s
      timeout: 3s
      retries: 15
    restart: unless-stopped

  # A throwaway certificate authority and the servers' certificate, made once into the
  # strider-tls volume (kept when it is there): the demo runs over HTTPS. For a real
  # incident, mount your own PKI's files there instead.
  certs:
    build:
      context: .
      dockerfile: docker/server.Dockerfile
    command: ["tls-cert", "--out", "/tls", "--keep", "--name", "server-a", "--name", "server-b", "--name", "localhost", "--name", "127.0.0.1"]
    volumes:
      - strider-tls:/tls
    restart: "no"

  server-a:
    build:
      context: .
      dockerfile: docker/server.Dockerfile
    environment:
      STRIDER_LISTEN: "0.0.0.0:8080"
      STRIDER_TLS_CERT: "/tls/cert.pem"
      STRIDER_TLS_KEY: "/tls/key.pem"
      STRIDER_DB: "postgres://strider:${STRIDER_PG_PASSWORD:-demo-postgres-secret}@postgres:5432/strider"
      STRIDER_BOOTSTRAP_TOKENS: "commander:${STRIDER_COMMANDER_TOKEN:-dd6772e9031cef2d85506d8c01d691ff},agent:ana:${STRIDER_ANA_TOKEN:-3c0d2d5acf14ffe83409413adb80ad06},agent:ben:${STRIDER_BEN_TOKEN:-8b539b2bb57c029b43fd107fb8c424cd},agent:cleo:${STRIDER_CLEO_TOKEN:-50ed45254197592ab6dde1295ee048bd}"
    ports:
      - "127.0.0.1:8080:8080"
    healthcheck:
      test: ["CMD", "/strider-server", "healthcheck", "--url", "https://127.0.0.1:8080/healthz", "--ca-cert", "/tls/ca.pem"]
      interval: 5s
      timeout: 3s
      retries: 5
      start_period: 5s
    volumes:
      - strider-tls:/tls:ro
    depends_on:
      postgres:
        condition: service_healthy
      certs:
        condition: service_completed_successfully
    restart: unless-stopped

  server-b:
    build:
      context: .
      dockerfile: docker/server.Dockerfile
    environment:
      STRIDER_LISTEN: "0.0.0.0:8080"
      STRIDER_TLS_CERT: "/tls/cert.pem"
      STRIDER_TLS_KEY: "/tls/key.pem"
      STRIDER_DB: "postgres://strider:${STRIDER_PG_PASSWORD:-demo-postgres-secret}@postgres:5432/strider"
      STRIDER_BOOTSTRAP_TOKENS: "commander:${STRIDER_COMMANDER_TOKEN:-dd6772e9031cef2d85506d8c01d691ff},agent:ana:${STRIDER_ANA_TOKEN:-3c0d2d5acf14ffe83409413adb80ad06},agent:ben:${STRIDER_BEN_TOKEN:-8b539b2bb57c029b43fd107fb8c424cd},agent:cleo:${STRIDER_CLEO_TOKEN:-50ed45254197592ab6dde1295ee048bd}"
    ports:
      - "127.0.0.1:8081:8080"
    healthcheck:
      test: ["CMD", "/strider-server", "healthcheck", "--url", "https://127.0.0.1:8080/healthz", "--ca-cert", "/tls/ca.pem"]
      interval: 5s
      timeout: 3s
      retries: 5
      start_period: 5s
    volumes:
      - strider-tls:/tls:ro
    depends_on:
      postgres:
        condition: service_healthy
      certs:
        condition: service_completed_successfully
    restart: unless-stopped

  # Each agent knows both instances; ana and cleo start on server-a, ben on server-b.
  agent-ana:
    build:
      context: .
      dockerfile: docker/agent.Dockerfile
    command: ["run"]
    environment:
      STRIDER_SERVER: "https://server-a:8080,https://server-b:8080"
      STRIDER_TOKEN: "${STRIDER_ANA_TOKEN:-3c0d2d5acf14ffe83409413adb80ad06}"
      STRIDER_RESPONDER: "ana"
      STRIDER_SOURCE: "sim:square"
      STRIDER_SPEED: "1"
      STRIDER_OUTBOX: "/state/outbox"
      STRIDER_CA_CERT: "/tls/ca.pem"
    tmpfs:
      - /state
    volumes:
      - strider-tls:/tls:ro
    depends_on:
      server-a:
        condition: service_healthy
      server-b:
        condition: service_healthy
    restart: unless-stopped

  agent-ben:
    build:
      context: .
      dockerfile: docker/agent.Dockerfile
    command: ["run"]
    environment:
      STRIDER_SERVER: "https://server-b:8080,https://server-a:8080"
      STRIDER_TOKEN: "${STRIDER_BEN_TOKEN:-8b539b2bb57c029b43fd107fb8c424cd}"
      STRIDER_RESPONDER: "ben"
      STRIDER_SOURCE: "sim:rectangle"
      STRIDER_SPEED: "1"
      STRIDER_OUTBOX: "/state/outbox"
      STRIDER_CA_CERT: "/tls/ca.pem"
    tmpfs:
      - /state
    volumes:
      - strider-tls:/tls:ro
    depends_on:
      server-a:
        condition: service_healthy
      server-b:
        condition: service_healthy
    restart: unless-stopped

  agent-cleo:
    build:
      context: .
      dockerfile: docker/agent.Dockerfile
    command: ["run"]
    environment:
      STRIDER_SERVER: "https://server-a:8080,https://server-b:8080"
      STRIDER_TOKEN: "${STRIDER_CLEO_TOKEN:-50ed45254197592ab6dde1295ee048bd}"
      STRIDER_RESPONDER: "cleo"
      STRIDER_SOURCE: "sim:stairs"
      STRIDER_SPEED: "1"
      STRIDER_OUTBOX: "/state/outbox"
      STRIDER_CA_CERT: "/tls/ca.pem"
    tmpfs:
      - /state
    volumes:
      - strider-tls:/tls:ro
    depends_on:
      server-a:
        condition: service_healthy
      server-b:
        condition: service_healthy
    restart: unless-stopped

# No fixed addresses: services by name, as in docker-compose.yml.
volumes:
  strider-pg:
  strider-tls:
