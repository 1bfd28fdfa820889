# Multi-stage build of the fisheye-depth binary and a small runtime image that carries the fast
# runtimes (OpenVINO, ONNX Runtime) from their wheels, as scripts/setup.sh installs them.
# models/ holds the default student (student-r18-320x192.onnx, committed), copied below;
# ./scripts/setup.sh also generates models/student-r18-untrained.onnx (timing, tests).
# Never built here (no image registry is reachable from the project's machines): docs/deploy.md.
FROM rust:1.89-bookworm AS build
RUN apt-get update && apt-get install -y --no-install-recommends libclang-dev && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN cargo build --profile dist --locked --bin fisheye-depth

# The runtimes' wheels into a venv, the same step and pins as scripts/setup.sh
# (scripts/requirements-runtime.txt).
FROM debian:bookworm-slim AS runtimes
RUN apt-get update && apt-get install -y --no-install-recommends python3 python3-venv \
    && rm -rf /var/lib/apt/lists/*
COPY scripts/requirements-runtime.txt /tmp/requirements-runtime.txt
RUN python3 -m venv /opt/fisheye-depth/cache/venv \
    && /opt/fisheye-depth/cache/venv/bin/pip install --no-cache-dir --disable-pip-version-check \
       -r /tmp/requirements-runtime.txt

FROM debian:bookworm-slim
RUN apt-get update && apt-get install -y --no-install-recommends ca-certificates libstdc++6 \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --create-home --groups video fisheye
COPY --from=build /src/target/dist/fisheye-depth /usr/local/bin/fisheye-depth
# Only the runtimes' libraries, at the venv layout the loader searches
# ($FISHEYE_DEPTH_CACHE/venv/lib/python3*/site-packages/...; infer/library.rs); no Python.
ARG SITE=/opt/fisheye-depth/cache/venv/lib/python3.11/site-packages
COPY --from=runtimes ${SITE}/openvino/libs ${SITE}/openvino/libs
COPY --from=runtimes ${SITE}/onnxruntime/capi/libonnxruntime.so* ${SITE}/onnxruntime/capi/
ENV FISHEYE_DEPTH_CACHE=/opt/fisheye-depth/cache
COPY configs /etc/fisheye-depth/configs
COPY models /opt/fisheye-depth/models
USER fisheye
WORKDIR /opt/fisheye-depth
# V4L2 cameras: pass them in with --device /dev/videoN (the user is in the `video` group).
# iceoryx2 shared memory lives in /dev/shm and /tmp/iceoryx2: run with --ipc=host (and a shared
# /tmp/iceoryx2) so that clients in other containers see the services.
# `docker run IMAGE bench --frames 10` reports `backend openvino`.
ENTRYPOINT ["fisheye-depth"]
CMD ["run"]
