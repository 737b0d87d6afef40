# Multi-stage build of the single `dyad` binary that serves every Dyad service.
# Build from the repository root: docker build -f deploy/Dockerfile -t dyad .
FROM rust:1.88-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin dyad

FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --home /var/lib/dyad dyad \
    && mkdir -p /var/lib/dyad && chown dyad /var/lib/dyad
COPY --from=build /src/target/release/dyad /usr/local/bin/dyad
USER dyad
ENV DYAD_DATA_DIR=/var/lib/dyad
VOLUME /var/lib/dyad
ENTRYPOINT ["dyad"]
