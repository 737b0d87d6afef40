# Multi-stage build of the single `dyad` binary that serves every Dyad service.
# Build from the repository root: docker build -f deploy/Dockerfile -t dyad .
# (Machines without an image registry: deploy/Dockerfile.offline, see deploy/README.md.)
FROM rust:1.88-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin dyad

FROM debian:bookworm-slim
# A numeric user: no passwd entry needed, the same uid in every image of the stack.
RUN mkdir -p /var/lib/dyad && chown 10001:10001 /var/lib/dyad
COPY --from=build /src/target/release/dyad /usr/local/bin/dyad
USER 10001:10001
ENV DYAD_DATA_DIR=/var/lib/dyad
VOLUME /var/lib/dyad
ENTRYPOINT ["dyad"]
