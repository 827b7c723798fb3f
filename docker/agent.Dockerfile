# strider-agent in an empty image: a static binary built on the host, nothing else.
#
#   RUSTFLAGS='-C target-feature=+crt-static' cargo build --release \
#       --target x86_64-unknown-linux-gnu -p strider-server -p strider-agent
#
# Configure it by environment: STRIDER_SERVER, STRIDER_TOKEN, STRIDER_RESPONDER,
# STRIDER_SOURCE (sim:square, a file under a mounted folder, serial:/dev/ttyUSB0, ...).
FROM scratch
COPY target/x86_64-unknown-linux-gnu/release/strider-agent /strider-agent
ENV STRIDER_OUTBOX=/state/outbox
ENTRYPOINT ["/strider-agent"]
CMD ["run"]
