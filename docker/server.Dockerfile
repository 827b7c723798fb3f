# strider-server in an empty image: a static binary built on the host, nothing else.
#
#   RUSTFLAGS='-C target-feature=+crt-static' cargo build --release \
#       --target x86_64-unknown-linux-gnu -p strider-server -p strider-agent
#   docker compose up --build
#
# The database lives on the volume at /data. There is no shell: the health check is the
# binary's own `healthcheck` subcommand.
FROM scratch
COPY target/x86_64-unknown-linux-gnu/release/strider-server /strider-server
ENV STRIDER_LISTEN=0.0.0.0:8080
ENV STRIDER_DB=/data/strider.db
VOLUME ["/data"]
EXPOSE 8080
ENTRYPOINT ["/strider-server"]
