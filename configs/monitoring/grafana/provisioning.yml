# Grafana provisioning of vcs-edge: the Prometheus data source and the fleet dashboard.
#
# One file for both: Grafana's data-source reader takes `datasources:` and its dashboard reader
# `providers:`, each ignoring the other's key, so put this file (a copy or a link) in both
# /etc/grafana/provisioning/datasources/ and /etc/grafana/provisioning/dashboards/, and the
# dashboard JSON in the provider's path:
#
#   install -Dm644 configs/monitoring/grafana/vcs-edge-fleet.json \
#       /var/lib/grafana/dashboards/vcs-edge/vcs-edge-fleet.json
#
# The dashboard's `datasource` variable defaults to the uid below, vcs-edge-prometheus (a plant
# that already has a Prometheus data source can pick it in the variable instead). The JSON is
# generated: python -m vcs_edge.metrics.dashboard > configs/monitoring/grafana/vcs-edge-fleet.json

apiVersion: 1

datasources:
  - name: Prometheus (vcs-edge)
    uid: vcs-edge-prometheus
    type: prometheus
    access: proxy
    url: http://localhost:9090
    isDefault: false
    editable: false
    jsonData:
      timeInterval: 15s  # the scrape interval of job vcs-edge (prometheus.yml)

providers:
  - name: vcs-edge
    orgId: 1
    folder: vcs-edge
    type: file
    disableDeletion: true
    allowUiUpdates: false  # the dashboard is generated: a change made in the UI would be lost
    updateIntervalSeconds: 60
    options:
      path: /var/lib/grafana/dashboards/vcs-edge
