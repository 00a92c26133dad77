# Prometheus for the compose topology: scrapes mapalign-server's /metrics (--metrics 0.0.0.0:9464).
global:
  scrape_interval: 15s
  evaluation_interval: 15s
# Recording and alerting rules (mounted next to this file by docker-compose.yml).
rule_files:
  - /etc/prometheus/rules.yml
scrape_configs:
  - job_name: mapalign
    metrics_path: /metrics
    static_configs:
      - targets: ["server:9464"]
        labels:
          site: field-laptop
