# Multi-stage build of the fisheye-depth binary and a small runtime image.
FROM rust:1.85-bookworm AS build
RUN apt-get update && apt-get install -y --no-install-recommends libclang-dev && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin fisheye-depth

FROM debian:bookworm-slim
RUN apt-get update && apt-get install -y --no-install-recommends ca-certificates && rm -rf /var/lib/apt/lists/* \
    && useradd --system --create-home --groups video fisheye
COPY --from=build /src/target/release/fisheye-depth /usr/local/bin/fisheye-depth
COPY configs /etc/fisheye-depth/configs
USER fisheye
# iceoryx2 shared memory lives in /dev/shm: run with --ipc=host (or a shared --shm-size) so that
# clients in other containers see the services.
ENTRYPOINT ["fisheye-depth"]
CMD ["calib", "check", "/etc/fisheye-depth/configs/synthetic.toml"]
