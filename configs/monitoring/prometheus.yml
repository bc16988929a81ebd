# Prometheus scrape config for a plant of vcs-edge daemons (an example: merge it into yours).
#
# One exporter per robot (`metrics.listen` in the robot's YAML; the default port is 9731, a PC
# with several robots uses 9731, 9732, ...). Listen on an address the Prometheus server can reach
# (the default 127.0.0.1 serves only a Prometheus on the same PC). The targets are files, so that
# the list of robots lives next to the plant's inventory and reloads without restarting Prometheus:
# targets/*.json, one entry per controller PC, one target per robot, with `robot` (= robot.name
# of its YAML), `cell` and `line` labels.
#
# Check: promtool check config configs/monitoring/prometheus.yml (also checks the rule file).

global:
  scrape_interval: 15s
  evaluation_interval: 15s

rule_files:
  - vcs-edge-rules.yml

# alerting:
#   alertmanagers:
#     - static_configs:
#         - targets: ["alertmanager.plant.example:9093"]

scrape_configs:
  - job_name: vcs-edge
    scrape_interval: 15s
    scrape_timeout: 5s
    # Every exported series already carries `robot`. The target's `robot` label gives it to `up`
    # too (so that "monitor down" names the robot and the dashboard can filter `up` by robot);
    # honor_labels keeps the exporter's value on its own series instead of renaming it to
    # `exported_robot`. Both are the same name when the target file is right.
    honor_labels: true
    file_sd_configs:
      - files:
          - targets/*.json
        refresh_interval: 1m
