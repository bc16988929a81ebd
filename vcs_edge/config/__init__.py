"""Per-robot YAML configuration -> frozen, validated :class:`RobotConfig`.

Every key is declared once, with its default, type, range and doc (:mod:`.schema`); every key
is checked and an unknown key is an error. Errors are :class:`ConfigError` with the file, the
1-based line of the offending key or value (from the YAML node marks, :mod:`.yaml_marks`) and
the dotted key path, e.g. ``configs/ns12.yaml:31: detector.alpha: expected a number ≥ 1, got
0.9``.

:func:`load_config` (:mod:`.loader`) also loads the DBC and checks the signal mapping and the
protocol frames against it, so a loaded config is one the daemon can run (``vcs-edge
check-config``). Relative paths (DBC, state and event directories) are relative to the YAML
file; ``$VAR`` and ``${VAR}`` are expanded from the environment in the directory keys (systemd
sets ``$STATE_DIRECTORY``).

Every key is documented in docs/configuration.md, whose tables are drawn from the declarations
(:mod:`.doc`).
"""

from vcs_edge.config.loader import iter_keys, load_config, override_bus, parse_host_port
from vcs_edge.config.schema import (
    CONFIG_FORMAT,
    EVENT_WINDOW_MAX_S,
    RECEIVE_BUFFER_MAX,
    RECEIVE_BUFFER_MIN,
    BusConfig,
    EventsConfig,
    JournalMode,
    MetricsConfig,
    Mode,
    ProtocolConfig,
    Reaction,
    RobotConfig,
    RobotSection,
    StateConfig,
    SupervisionConfig,
    config_hash,
)
from vcs_edge.config.yaml_marks import MAX_CONFIG_BYTES, MAX_DEPTH, MAX_INTEGER, MAX_VALUES

__all__ = [
    "CONFIG_FORMAT",
    "EVENT_WINDOW_MAX_S",
    "MAX_CONFIG_BYTES",
    "MAX_DEPTH",
    "MAX_INTEGER",
    "MAX_VALUES",
    "RECEIVE_BUFFER_MAX",
    "RECEIVE_BUFFER_MIN",
    "BusConfig",
    "EventsConfig",
    "JournalMode",
    "MetricsConfig",
    "Mode",
    "ProtocolConfig",
    "Reaction",
    "RobotConfig",
    "RobotSection",
    "StateConfig",
    "SupervisionConfig",
    "config_hash",
    "iter_keys",
    "load_config",
    "override_bus",
    "parse_host_port",
]
