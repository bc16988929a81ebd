"""A real Prometheus scraping a real daemon, and the dashboard's panels drawn from it.

    python -m bench.dashboard [--out docs/img/dashboard.png]

:class:`PrometheusRig` starts Debian's ``prometheus`` on a loopback port with the plant's rule
file (``configs/monitoring/vcs-edge-rules.yml``), scraping every second a ``vcs-edge demo
--metrics`` (the simulated arm and the daemon in lock-step: learning, then a collision and its
stop), and answers PromQL over Prometheus's HTTP API. ``tests/monitoring/test_prometheus_live.py``
runs every panel query of :data:`vcs_edge.metrics.dashboard.PANELS` on it; :func:`main` draws the
same queries' results with matplotlib (Grafana is not packaged here), the picture in
docs/daemon.md.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path
from types import TracebackType
from typing import Any

from bench.common import ROOT, free_ports, pyplot, save_figure

RULES = ROOT / "configs" / "monitoring" / "vcs-edge-rules.yml"
ROBOT = "ns12"  # robot.name of the packaged config the demo runs


class RigError(RuntimeError):
    pass


class PrometheusRig:
    """``with PrometheusRig(tmp) as rig:`` a Prometheus (``rig.query``) and the demo it scrapes;
    ``hold_s``: how long the demo's endpoint stays up after its run."""

    def __init__(self, workdir: Path, *, hold_s: float = 25.0, pace: float | None = None) -> None:
        self.dir = Path(workdir)
        self.hold_s = hold_s
        self.pace = pace
        self.prom_port, self.demo_port = free_ports(2)
        self._procs: list[subprocess.Popen[bytes]] = []
        self.demo: subprocess.Popen[bytes] | None = None

    # --- life ------------------------------------------------------------------------------
    def __enter__(self) -> PrometheusRig:
        exe = shutil.which("prometheus")
        if exe is None:
            raise RigError("prometheus not found: apt-get install prometheus")
        config = self.dir / "prometheus.yml"
        config.write_text(
            json.dumps(  # JSON is YAML
                {
                    "global": {"scrape_interval": "1s", "evaluation_interval": "1s"},
                    "rule_files": [str(RULES)],
                    "scrape_configs": [
                        {
                            "job_name": "vcs-edge",
                            "honor_labels": True,
                            "static_configs": [
                                {
                                    "targets": [f"127.0.0.1:{self.demo_port}"],
                                    "labels": {"robot": ROBOT, "cell": "test"},
                                }
                            ],
                        }
                    ],
                }
            )
        )
        try:
            self._start(
                [
                    exe,
                    f"--config.file={config}",
                    f"--storage.tsdb.path={self.dir / 'tsdb'}",
                    f"--web.listen-address=127.0.0.1:{self.prom_port}",
                ],
                self.dir / "prometheus.log",
            )
            self._wait(lambda: self._get("/-/ready") is not None, 30, "Prometheus ready")
            # Its first scrape comes seconds after ready (target updates are throttled): the
            # demo starts once scraping has (up = 0), so the series are seen at 0 before the
            # stop and rate() counts it (a first sample of 1 is no increase).
            self.wait_for('up{job="vcs-edge"}', 60)
            demo = [
                sys.executable, "-m", "vcs_edge", "demo", "--no-plot", "--json",
                "--metrics", f"127.0.0.1:{self.demo_port}", "--hold", str(self.hold_s),
                "--out-dir", str(self.dir / "demo"),
            ]  # fmt: skip
            if self.pace is not None:
                demo += ["--pace", str(self.pace)]
            self.demo = self._start(demo, self.dir / "demo.log")
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        for proc in reversed(self._procs):
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        self._procs.clear()

    def _start(self, argv: list[str], log: Path) -> subprocess.Popen[bytes]:
        with log.open("wb") as out:
            proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, cwd=self.dir)
        self._procs.append(proc)
        return proc

    def logs(self) -> str:
        parts = []
        for name in ("demo.log", "prometheus.log"):
            path = self.dir / name
            if path.exists():
                parts.append(
                    f"--- {name} (last lines)\n"
                    + "\n".join(path.read_text(errors="replace").splitlines()[-30:])
                )
        return "\n".join(parts)

    # --- Prometheus's HTTP API ------------------------------------------------------------
    def _get(self, path: str, params: dict[str, str] | None = None) -> Any:
        url = f"http://127.0.0.1:{self.prom_port}{path}"
        if params:
            url += "?" + urllib.parse.urlencode(params)
        try:
            with urllib.request.urlopen(url, timeout=10) as r:
                body = r.read()
        except OSError:
            return None
        try:
            return json.loads(body)
        except ValueError:
            return body

    def api(self, path: str, **params: str) -> Any:
        doc = self._get("/api/v1/" + path, params)
        if not isinstance(doc, dict) or doc.get("status") != "success":
            raise RigError(f"{path} {params}: {doc!r}")
        return doc["data"]

    def query(self, expr: str) -> list[dict[str, Any]]:
        """The instant vector (or scalar as one element) of ``expr`` now."""
        data = self.api("query", query=expr)
        if data["resultType"] in ("scalar", "string"):
            return [{"metric": {}, "value": data["result"]}]
        return list(data["result"])

    def value(self, expr: str) -> float:
        result = self.query(expr)
        if len(result) != 1:
            raise RigError(f"{expr}: {len(result)} series, expected one")
        return float(result[0]["value"][1])

    def query_range(self, expr: str, start: float, end: float, step: float) -> list[Any]:
        data = self.api("query_range", query=expr, start=str(start), end=str(end), step=str(step))
        return list(data["result"])

    def _wait(self, ok: Any, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not ok():
            if time.monotonic() > deadline:
                raise RigError(f"timed out waiting for {what}\n{self.logs()}")
            for proc in self._procs:
                if proc.poll() is not None and proc is not self.demo:
                    raise RigError(f"{proc.args[0]} exited {proc.returncode}\n{self.logs()}")
            time.sleep(0.2)

    def wait_for(self, expr: str, timeout: float = 120.0) -> None:
        """Until ``expr`` returns a series (e.g. ``vcs_edge_stops_sent_total > 0``)."""

        def ok() -> bool:
            try:
                return bool(self.query(expr))
            except RigError:
                return False

        self._wait(ok, timeout, expr)


def panel_expr(expr: str) -> str:
    """A panel's query as Prometheus runs it: Grafana's ``$robot`` variable at "All"."""
    return expr.replace("$robot", ".*")


def main(argv: list[str] | None = None) -> int:
    from vcs_edge.metrics.dashboard import PANELS

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", default=str(ROOT / "docs" / "img" / "dashboard.png"))
    args = ap.parse_args(argv)
    plt = pyplot()

    with tempfile.TemporaryDirectory() as tmp, PrometheusRig(Path(tmp), hold_s=20.0) as rig:
        start = time.time()
        rig.wait_for("vcs_edge_stops_sent_total > 0")
        time.sleep(15.0)
        end = time.time()
        results = [
            [rig.query_range(panel_expr(q), start, end, 1.0) for q in p.queries] for p in PANELS
        ]
    cols = 3
    rows = math.ceil(len(PANELS) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(15, 2.6 * rows), squeeze=False)
    for ax, panel, series_sets in zip(axes.flat, PANELS, results, strict=False):
        ax.set_title(panel.title, fontsize=9)
        for legend, series in zip(panel.legends, series_sets, strict=True):
            for s in series:
                t = [float(x) - start for x, _ in s["values"]]
                y = [float(v) for _, v in s["values"]]
                label = legend
                for key, val in s["metric"].items():
                    label = label.replace("{{" + key + "}}", val)
                ax.plot(t, y, label=label[:28], lw=1)
        ax.tick_params(labelsize=7)
        if len(ax.lines) <= 6:
            ax.legend(fontsize=6, loc="best")
        ax.set_xlabel("s since the demo started", fontsize=7)
    for ax in list(axes.flat)[len(PANELS) :]:
        ax.axis("off")
    fig.suptitle(
        "vcs-edge fleet dashboard: every panel's query on a real Prometheus scraping "
        "`vcs-edge demo --metrics` (learning, then a collision at ~10 s)",
        fontsize=10,
    )
    save_figure(fig, Path(args.out), 80)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
