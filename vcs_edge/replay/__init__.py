"""Offline replay of recorded logs: tabular CSV (tabular.py) and CAN logs (canlog.py)."""
