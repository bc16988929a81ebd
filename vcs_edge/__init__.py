"""vcs-edge: a virtual collision sensor for industrial robots (Indri et al., Sensors 2017)."""

from vcs_edge import _build

__version__ = "0.1.0"

_build.install()  # the detector's compiled build, or its pure-Python source (vcs_edge/_build.py)
