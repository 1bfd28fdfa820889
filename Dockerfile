# Multi-stage build of the fisheye-depth binary and a small runtime image.
# models/ holds the default student (student-r18-320x192.onnx, committed), copied below;
# ./scripts/setup.sh also generates models/student-r18-untrained.onnx (timing, tests).
FROM rust:1.89-bookworm AS build
RUN apt-get update && apt-get install -y --no-install-recommends libclang-dev && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN cargo build --profile dist --locked --bin fisheye-depth

FROM debian:bookworm-slim
RUN apt-get update && apt-get install -y --no-install-recommends ca-certificates && rm -rf /var/lib/apt/lists/* \
    && useradd --system --create-home --groups video fisheye
COPY --from=build /src/target/dist/fisheye-depth /usr/local/bin/fisheye-depth
COPY configs /etc/fisheye-depth/configs
COPY models /opt/fisheye-depth/models
USER fisheye
WORKDIR /opt/fisheye-depth
# V4L2 cameras: pass them in with --device /dev/videoN (the user is in the `video` group).
# iceoryx2 shared memory lives in /dev/shm and /tmp/iceoryx2: run with --ipc=host (and a shared
# /tmp/iceoryx2) so that clients in other containers see the services.
ENTRYPOINT ["fisheye-depth"]
CMD ["run"]
