# Prometheus: scraping asterism-server's GET /metrics over HTTPS.
# Merge the scrape_configs entry into /etc/prometheus/prometheus.yml.
#
# /etc/prometheus/asterism.key holds a viewer API key (POST /v1/keys with "role": "viewer"),
# the key alone on one line; owned by the prometheus user, mode 0600.
# /etc/prometheus/asterism-ca.crt is the site CA that signed the server's certificate.

global:
  scrape_interval: 15s
  evaluation_interval: 15s

# Alerting rules for the metrics docs/installing.md names ("Monitoring"), in a file of their own:
# rule_files:
#   - asterism-alerts.yml

scrape_configs:
  - job_name: asterism
    scheme: https
    metrics_path: /metrics
    authorization:
      type: Bearer
      credentials_file: /etc/prometheus/asterism.key
    tls_config:
      ca_file: /etc/prometheus/asterism-ca.crt
      # server_name: fleet.plant.example   # when the target is given by IP address
    static_configs:
      - targets: ["fleet.plant.example:8443"]   # the server's http_addr
        labels:
          site: plant
