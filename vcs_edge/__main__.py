"""``python -m vcs_edge`` is the ``vcs-edge`` command."""

from vcs_edge.cli import console_main

console_main()
