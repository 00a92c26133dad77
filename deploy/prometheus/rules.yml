# Recording and alerting rules on mapalign-server's metrics (every metric: server/README.md#metrics).
# Loaded by deploy/prometheus/prometheus.yml (rule_files); check with `promtool check rules`.
# tests/service_api_test.cc checks that every mapalign_ name used here is one the server exports.
groups:
  - name: mapalign-recording
    rules:
      # Align latency as robots see it (answers only: instant refusals would pull it down exactly
      # when the server is overloaded).
      - record: mapalign:align_request_duration_seconds:p90_5m
        expr: >
          histogram_quantile(0.9, sum by (instance, le)
            (rate(mapalign_request_duration_seconds_bucket{method="Align",code="OK"}[5m])))
      # Waiting for a worker, Align and Localize alignments together.
      - record: mapalign:queue_wait_seconds:p90_5m
        expr: >
          histogram_quantile(0.9, sum by (instance, le) (rate(mapalign_queue_wait_seconds_bucket[5m])))
      # Busy workers: pipeline seconds per second (close to --workers: saturated).
      - record: mapalign:align_duration_seconds:rate5m
        expr: sum by (instance) (rate(mapalign_align_duration_seconds_sum[5m]))
      # Where the pipeline's time goes.
      - record: mapalign:align_stage_duration_seconds:rate5m
        expr: sum by (instance, stage) (rate(mapalign_align_duration_seconds_sum[5m]))
      # Share of answers whose best hypothesis is at most 0.5 likely, or that have none.
      - record: mapalign:answers_unconfident:ratio1h
        expr: >
          (sum by (instance) (rate(mapalign_answer_confidence_ratio_bucket{le="0.5"}[1h]))
            + sum by (instance) (rate(mapalign_answers_without_hypothesis_total[1h])))
          / (sum by (instance) (rate(mapalign_answer_confidence_ratio_count[1h]))
            + sum by (instance) (rate(mapalign_answers_without_hypothesis_total[1h])))
  - name: mapalign-alerts
    rules:
      - alert: MapalignBusy
        expr: sum by (instance) (rate(mapalign_requests_total{code="RESOURCE_EXHAUSTED"}[5m])) > 0.05
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }} refuses work (RESOURCE_EXHAUSTED): add workers or replicas"
      - alert: MapalignSlowQueue
        expr: mapalign:queue_wait_seconds:p90_5m > 10
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: alignments wait over 10 s for a worker (p90)"
      - alert: MapalignIndexCacheUnusable
        expr: increase(mapalign_index_cache_misses_total{reason="unusable"}[1h]) > 0
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }} found a corrupt map index cache entry and rebuilt it (disk?)"
