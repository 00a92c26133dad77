# Prometheus from Debian 12's package (2.42), so that the demo needs no registry but Debian's.
#   docker build -t mapalign-prometheus:dev deploy/prometheus
# The configuration is mounted at /etc/prometheus/prometheus.yml (docker-compose.yml); the data
# lives in /prometheus, a volume.
FROM debian:12-slim
ENV DEBIAN_FRONTEND=noninteractive
RUN apt-get update -q \
 && apt-get install -y -q --no-install-recommends prometheus ca-certificates \
 && rm -rf /var/lib/apt/lists/* \
 && install -d -o prometheus -g prometheus /prometheus
USER prometheus
WORKDIR /prometheus
EXPOSE 9090
VOLUME ["/prometheus"]
ENTRYPOINT ["/usr/bin/prometheus"]
CMD ["--config.file=/etc/prometheus/prometheus.yml", "--storage.tsdb.path=/prometheus"]
