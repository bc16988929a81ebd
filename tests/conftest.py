"""Test-suite settings shared by every test directory."""

from __future__ import annotations

import os

from hypothesis import settings

# CI (and any run with CI set) explores a fixed sequence of examples, so that a green or red run
# is reproducible on a fresh machine; a developer's run explores new examples each time.
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None, print_blob=True)
settings.load_profile("ci" if os.environ.get("CI") else "dev")
