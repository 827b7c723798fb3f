# Strider in containers: one server and three simulated responders walking the paper's
# experiments. The images build the binaries themselves (docker/*.Dockerfile: a Rust stage,
# then an empty image with the static binary), so the host needs Docker alone:
#
#   docker compose up --build
#
# Everything goes over HTTPS, with a throwaway authority the `certs` job makes. The
# dashboard is then on https://127.0.0.1:8080/ with the commander token below; a browser
# does not know that authority: `docker compose cp server:/tls/ca.pem .` and import it
# (or accept the warning once).
# The tokens here are demo values: set your own secrets (`openssl rand -hex 16`) in a `.env` file
# beside this one (STRIDER_COMMANDER_TOKEN=..., STRIDER_ANA_TOKEN=..., ...).
services:
  # A throwaway certificate authority and the servers' certificate, made once into the
  # strider-tls volume (kept when it is there): the demo runs over HTTPS. For a real
  # incident, mount your own PKI's files there instead.
  certs:
    build:
      context: .
      dockerfile: docker/server.Dockerfile
    command: ["tls-cert", "--out", "/tls", "--keep", "--name", "server", "--name", "localhost", "--name", "127.0.0.1"]
    volumes:
      - strider-tls:/tls
    restart: "no"

  server:
    build:
      context: .
      dockerfile: docker/server.Dockerfile
    environment:
      STRIDER_LISTEN: "0.0.0.0:8080"
      STRIDER_TLS_CERT: "/tls/cert.pem"
      STRIDER_TLS_KEY: "/tls/key.pem"
      STRIDER_DB: "/data/strider.db"
      STRIDER_BOOTSTRAP_TOKENS: "commander:${STRIDER_COMMANDER_TOKEN:-dd6772e9031cef2d85506d8c01d691ff},agent:ana:${STRIDER_ANA_TOKEN:-3c0d2d5acf14ffe83409413adb80ad06},agent:ben:${STRIDER_BEN_TOKEN:-8b539b2bb57c029b43fd107fb8c424cd},agent:cleo:${STRIDER_CLEO_TOKEN:-50ed45254197592ab6dde1295ee048bd}"
    volumes:
      - strider-data:/data
      - strider-tls:/tls:ro
    ports:
      - "127.0.0.1:8080:8080"
    healthcheck:
      test: ["CMD", "/strider-server", "healthcheck", "--url", "https://127.0.0.1:8080/healthz", "--ca-cert", "/tls/ca.pem"]
      interval: 5s
      timeout: 3s
      retries: 5
      start_period: 5s
    depends_on:
      certs:
        condition: service_completed_successfully
    restart: unless-stopped

  # Each agent walks its path once, in real time, then exits; `restart` starts a new walk
  # (a new session: the outbox is on a tmpfs). For a real IMU, put the outbox on a volume.
  agent-ana:
    build:
      context: .
      dockerfile: docker/agent.Dockerfile
    command: ["run"]
    environment:
      STRIDER_SERVER: "https://server:8080"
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
      server:
        condition: service_healthy
    restart: unless-stopped

  agent-ben:
    build:
      context: .
      dockerfile: docker/agent.Dockerfile
    command: ["run"]
    environment:
      STRIDER_SERVER: "https://server:8080"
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
      server:
        condition: service_healthy
    restart: unless-stopped

  agent-cleo:
    build:
      context: .
      dockerfile: docker/agent.Dockerfile
    command: ["run"]
    environment:
      STRIDER_SERVER: "https://server:8080"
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
      server:
        condition: service_healthy
    restart: unless-stopped

# No fixed addresses: the services find each other by name on compose's default network
# (the binaries are static musl builds, whose resolver reads the container's /etc/hosts and
# /etc/resolv.conf, which docker provides even in an empty image).
volumes:
  strider-data:
  strider-tls:
