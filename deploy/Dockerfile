# hdmapd container image: multi-stage on debian:12.
#   docker build -f deploy/Dockerfile -t hdmap .        (from the repository root)
# Stage "build" installs the build dependencies through deploy/install-deps.sh (the same list CI
# uses) and builds hdmapd, hdmap-worker and hdmapctl; stage "runtime" carries hdmapd and
# hdmap-worker (the same libraries: run the worker with `--entrypoint /usr/local/bin/hdmap-worker`)
# and only the shared libraries they link. hdmapctl (which links PCL for its point-cloud commands) stays in the build
# stage: `docker build --target build` gives an image with both tools.
# CI validates this file and deploy/compose.yaml without a Docker engine (`docker-compose config
# -q`); the image itself is not built there.

FROM debian:12 AS build
ENV DEBIAN_FRONTEND=noninteractive
WORKDIR /src
COPY deploy/apt-packages.txt deploy/install-deps.sh deploy/
RUN bash deploy/install-deps.sh && rm -rf /var/lib/apt/lists/*
COPY . .
RUN cmake --preset release -DHDMAP_BUILD_TESTS=OFF -DHDMAP_BUILD_BENCH=OFF > /dev/null \
 && cmake --build build/release --target hdmapd hdmap-worker hdmapctl -j"$(nproc)" \
 && install -m 0755 build/release/server/hdmapd build/release/workers/hdmap-worker build/release/client/hdmapctl \
      /usr/local/bin/

FROM debian:12-slim AS runtime
ENV DEBIAN_FRONTEND=noninteractive
# The run-time libraries of hdmapd (ldd build/release/server/hdmapd); their dependencies follow.
RUN apt-get update -qq \
 && apt-get install -y -qq --no-install-recommends \
      libgrpc++1.51 libprotobuf32 libopenvdb10.0 libtbb12 libdraco7 libgeographiclib23 \
      libspdlog1.10 libfmt9 libyaml-cpp0.7 libsqlite3-0 libpq5 libcurl4 libssl3 libxxhash0 zlib1g libcpp-httplib0.11 libcairo2 ca-certificates \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --home-dir /var/lib/hdmap hdmap \
 && mkdir -p /var/lib/hdmap /etc/hdmap \
 && chown hdmap:hdmap /var/lib/hdmap
COPY --from=build /usr/local/bin/hdmapd /usr/local/bin/hdmap-worker /usr/local/bin/
COPY deploy/hdmap.example.yaml /etc/hdmap/hdmap.yaml
USER hdmap
VOLUME ["/var/lib/hdmap"]
EXPOSE 50051 8080
HEALTHCHECK --interval=10s --timeout=5s --start-period=10s --retries=3 \
  CMD ["/usr/local/bin/hdmapd", "--health-check", "127.0.0.1:50051"]
# SIGTERM: graceful shutdown (streams ended and checkpointed), exit 0.
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/hdmapd", "--config", "/etc/hdmap/hdmap.yaml"]
