"""Prometheus metrics of the daemon (issue 13): the catalogue of names, the exporter, the
dashboard and the reader behind ``vcs-edge top``. See docs/daemon.md, "Metrics"."""
