"""vcs-edge: a virtual collision sensor for industrial robots (Indri et al., Sensors 2017)."""

__version__ = "0.1.0"
