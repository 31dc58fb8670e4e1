# syntax=docker/dockerfile:1
# The container image of cbfly's campaign runner (docs/scale-out.md, Kubernetes): cbfly-sim and
# the bundled campaign files, nothing else. Build from the repository's root, which is the
# context (.dockerignore keeps target/, out/, the virtual environments, the docs and the fuzz
# corpora out of it):
#
#   docker build -f deploy/Dockerfile -t REGISTRY/cbfly-sim:TAG .
#
# Stage 1 builds `cbfly-sim` in the release profile. The whole workspace is copied because
# cargo reads every member's manifest; only cbfly-sim and what it depends on are compiled.
# iceoryx2's bindings are generated with bindgen at build time, which needs libclang.
ARG RUST_VERSION=1.95
FROM rust:${RUST_VERSION}-bookworm AS build
RUN apt-get update \
    && apt-get install -y --no-install-recommends clang libclang-dev \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN cargo build --release --locked -p cbfly-sim --bin cbfly-sim \
    && cp target/release/cbfly-sim /usr/local/bin/cbfly-sim

# Stage 2: a slim Debian of the same release (the binary needs only glibc, libm and libgcc_s),
# running as an unprivileged user; results go to /results (a shared volume in the Jobs).
FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --user-group --home-dir /results --no-create-home cbfly \
    && mkdir -p /results \
    && chown cbfly:cbfly /results
COPY --from=build /usr/local/bin/cbfly-sim /usr/local/bin/cbfly-sim
COPY host-sim/campaigns /opt/cbfly/campaigns
USER cbfly
WORKDIR /results
ENTRYPOINT ["/usr/local/bin/cbfly-sim"]
CMD ["campaign", "/opt/cbfly/campaigns/smoke.toml", "--out", "/results/smoke"]
