# syntax=docker/dockerfile:1
# strider-server in an empty image, built from this tree: a Rust stage makes a static musl
# binary for the platform being built, and the image holds that binary alone. musl's
# resolver works in a static binary (it reads the /etc/hosts and /etc/resolv.conf docker
# gives every container), so services are reached by name.
#
#   docker build -f docker/server.Dockerfile -t strider-server .
#   docker buildx build --platform linux/amd64,linux/arm64 -f docker/server.Dockerfile .
#
# The database lives on the volume at /data. There is no shell: the health check is the
# binary's own `healthcheck` subcommand.
FROM rust:1.95-bookworm AS build
RUN apt-get update && apt-get install -y --no-install-recommends musl-tools && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
ENV CARGO_TARGET_DIR=/build
RUN target="$(uname -m)-unknown-linux-musl" && rustup target add "$target" && cargo build --release --locked --target "$target" -p strider-server && cp "/build/$target/release/strider-server" /strider-server

FROM scratch
COPY --from=build /strider-server /strider-server
ENV STRIDER_LISTEN=0.0.0.0:8080
ENV STRIDER_DB=/data/strider.db
VOLUME ["/data"]
EXPOSE 8080
ENTRYPOINT ["/strider-server"]
