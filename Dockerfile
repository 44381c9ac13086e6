# pushlearn service image: build in a Rust image, run as a non-root user on a slim Debian.
#   docker build -t pushlearn .
#   docker run -p 8080:8080 -v pushlearn-data:/data \
#     -e 'PUSHLEARN_AUTH__TOKENS=[{token="robot-secret-1",role="write"},{token="dash-secret-1",role="read"}]' \
#     pushlearn
# Inside a container the service listens on 0.0.0.0, which it only does with tokens configured
# (environment as above, or a config file mounted and passed with --config).

FROM rust:1.95-bookworm AS build
WORKDIR /src
# The whole crate (Cargo.toml may name benches and tests); .dockerignore keeps target/ and data out.
COPY . .
RUN cargo build --release --locked --bin pushlearn

FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --home-dir /data --shell /usr/sbin/nologin pushlearn \
    && mkdir -p /data && chown pushlearn:pushlearn /data
COPY --from=build /src/target/release/pushlearn /usr/local/bin/pushlearn
USER pushlearn
VOLUME ["/data"]
EXPOSE 8080
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/pushlearn"]
CMD ["serve", "--listen", "0.0.0.0:8080", "--data-dir", "/data"]
