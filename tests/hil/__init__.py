"""Hardware-in-the-loop tests: run with tests/hil/run (see docs/testing.md)."""
