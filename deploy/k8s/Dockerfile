# An image for deploy/k8s/collect-job.yaml: the release binary built on Debian 12 (it links only
# glibc, libm and libgcc_s), on the same Debian. From the repository root (the build context is
# a folder holding only the binary, not the multi-gigabyte target/):
#   cargo build --release --bin ssgrasp
#   mkdir -p /tmp/ssgrasp-image && cp target/release/ssgrasp /tmp/ssgrasp-image/
#   docker build -f deploy/k8s/Dockerfile -t ssgrasp:latest /tmp/ssgrasp-image
# then push it where the cluster pulls from and name that image in collect-job.yaml.
# Not built by the tests.
FROM debian:bookworm-slim
COPY ssgrasp /usr/local/bin/ssgrasp
ENTRYPOINT []
