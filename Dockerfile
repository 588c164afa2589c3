# SALM server image, in three stages:
#   builder      compiles `salm` (release) in the official Rust image;
#   onnxruntime  takes ONNX Runtime's shared library from its PyPI wheel (the wheel carries
#                libonnxruntime.so since 1.19), so no C++ toolchain or GitHub download is needed;
#   runtime      debian:bookworm-slim with the binary, the models, the library (found through
#                ORT_DYLIB_PATH) and a non-root user; the SQLite database lives in the /data volume.
# Kept deliberately plain: no Docker engine runs where this project is developed, so the file is
# written to be read and reviewed, and has not been built there.
#
#   docker build -t salm .
#   docker run --rm -p 8080:8080 -v salm-data:/data salm

FROM rust:1 AS builder
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin salm

FROM debian:bookworm-slim AS onnxruntime
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3 python3-pip \
    && rm -rf /var/lib/apt/lists/*
# --target keeps pip away from the system Python (PEP 668); only the wheel's files are wanted.
RUN python3 -m pip install --no-cache-dir --no-deps --target /wheel onnxruntime==1.31.1 \
    && mkdir -p /opt/onnxruntime/lib \
    && cp -a /wheel/onnxruntime/capi/libonnxruntime*.so* /opt/onnxruntime/lib/ \
    && cd /opt/onnxruntime/lib \
    && ln -sf "$(ls libonnxruntime.so.* | head -n 1)" libonnxruntime.so

FROM debian:bookworm-slim AS runtime
RUN apt-get update \
    && apt-get install -y --no-install-recommends ca-certificates libstdc++6 \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --user-group --home-dir /data --shell /usr/sbin/nologin salm \
    && mkdir -p /data \
    && chown salm:salm /data
COPY --from=onnxruntime /opt/onnxruntime /opt/onnxruntime
COPY --from=builder /src/target/release/salm /usr/local/bin/salm
# The navigators look for their ONNX models under models/ relative to the working directory.
COPY --from=builder /src/models /opt/salm/models
ENV ORT_DYLIB_PATH=/opt/onnxruntime/lib/libonnxruntime.so \
    RUST_LOG=info
USER salm
WORKDIR /opt/salm
VOLUME /data
EXPOSE 8080
ENTRYPOINT ["salm"]
CMD ["serve", "--bind", "0.0.0.0:8080", "--db", "/data/salm.db"]
