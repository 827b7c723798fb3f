# syntax=docker/dockerfile:1
# strider-agent in an empty image, built from this tree as docker/server.Dockerfile builds
# the server: a static musl binary for the platform being built, and nothing else.
#
#   docker build -f docker/agent.Dockerfile -t strider-agent .
#   docker buildx build --platform linux/amd64,linux/arm64 -f docker/agent.Dockerfile .
#
# Configure it by environment: STRIDER_SERVER, STRIDER_TOKEN, STRIDER_RESPONDER,
# STRIDER_SOURCE (sim:square, a file under a mounted folder, serial:/dev/ttyUSB0, ...).
FROM rust:1.95-bookworm AS build
RUN apt-get update && apt-get install -y --no-install-recommends musl-tools && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
ENV CARGO_TARGET_DIR=/build
RUN target="$(uname -m)-unknown-linux-musl" && rustup target add "$target" && cargo build --release --locked --target "$target" -p strider-agent && cp "/build/$target/release/strider-agent" /strider-agent

FROM scratch
COPY --from=build /strider-agent /strider-agent
ENV STRIDER_OUTBOX=/state/outbox
ENTRYPOINT ["/strider-agent"]
CMD ["run"]
