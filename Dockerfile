# syntax=docker/dockerfile:1
# Multi-stage build of the taskplace server: a locked release build, then a slim runtime image that runs
# as a non-root user with its store in /data.

FROM rust:1.95-slim-bookworm AS build
WORKDIR /src
# Dependencies first, so that source edits do not rebuild them.
COPY Cargo.toml Cargo.lock build.rs ./
COPY proto ./proto
COPY migrations ./migrations
COPY benches ./benches
COPY examples ./examples
COPY src ./src
RUN cargo build --release --locked --bin taskplace \
 && strip target/release/taskplace

FROM debian:bookworm-slim AS runtime
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates \
 && rm -rf /var/lib/apt/lists/* \
 && groupadd --system --gid 10001 taskplace \
 && useradd --system --uid 10001 --gid taskplace --home-dir /data --shell /usr/sbin/nologin taskplace \
 && mkdir -p /data \
 && chown taskplace:taskplace /data
COPY --from=build /src/target/release/taskplace /usr/local/bin/taskplace
USER taskplace:taskplace
WORKDIR /data
VOLUME ["/data"]
ENV TASKPLACE_ADDR=0.0.0.0:8080 \
    TASKPLACE_DATABASE_URL=sqlite:///data/taskplace.db
EXPOSE 8080
# No curl in the image: the binary checks its own readiness (GET /readyz over TCP).
HEALTHCHECK --interval=15s --timeout=5s --start-period=10s --retries=3 \
  CMD ["taskplace", "healthcheck", "--addr", "127.0.0.1:8080"]
STOPSIGNAL SIGTERM
ENTRYPOINT ["taskplace"]
CMD ["serve"]
