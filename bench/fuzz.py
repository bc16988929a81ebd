"""Fuzzing the daemon's inputs while a simulated robot collides (issue 15, item 6).

    python -m bench.fuzz            # 10^6 frames of each kind (~10 min on 2 cores)
    python -m bench.fuzz --quick    # 2·10^4 of each (< 1 min)

**The robot**: the simulator's left→right run that hits the box (``configs/
example-left-right-eos.csv``: 250 Hz, 15 s, contact from 9.90 s to the end), played in a loop
through the default protocol's frames with the cycle counter running on, so it collides once
every 15 s. **The daemon**: on the lock-step rig (``vcs_edge.daemon.lockstep``, simulated
clock, the frames' stamps = that clock; unfiltered, so that every fuzz frame reaches the codec),
``configs/ns12.yaml`` as shipped (protect mode, basic sensitivity). **The PLC** sends a valid
RESET 1 s after each stop, as an operator would, so that one fault does not end the run.

**Fuzz**: ``RATE`` extra frames per control cycle, each at a random place among the robot's
frames, of one kind per run:

* ``reject``: frames the codec must refuse (our IDs with a wrong DLC, as remote or CAN FD
  frames, with 29-bit IDs; IDs of no message);
* ``replay``: genuine robot frames of the last 2 s, sent again;
* ``random``: random payloads on the current-frame IDs (a faulty node; the default protocol's
  E2E CRC refuses all but 1 in 256 of them);
* ``error``: error frames with random error classes (python-can ``is_error_frame``);
* ``armed``: the feedforward frame that carries Armed, with Armed = 0, the current cycle
  counter, random currents and a valid CRC (a spoofed disarm by a sender that knows the
  public E2E rule), sent before the genuine frames.

**Reported** per kind, against the same run without fuzz: contacts caught (a COLLISION stop in
[onset, end + 0.1 s]), contacts *covered* (caught, or the robot already stopped by a latched
stop of any reason), false stops (a COLLISION stop outside every contact), faults by reason,
fuzz and robot frames, and frames per second through the rig (the PLC node's sends and the
rig's ``pump``, over the whole run; the virtual bus's copies are in it).
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import random
import tempfile
import time
from collections import Counter, deque
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from bench.common import ROOT, fan_out, virtual_config
from vcs_edge.config import RobotConfig
from vcs_edge.daemon.lockstep import LockStep, private_channel
from vcs_edge.frames import Command, CommandCode, StopReason

RUN = ROOT / "configs" / "example-left-right-eos.csv"
RESULTS = ROOT / "bench" / "results" / "fuzz.json"
KINDS = ("reject", "replay", "random", "error", "armed")
RATE = 10  # fuzz frames per control cycle
RESET_AFTER_S = 1.0
N = 6


@dataclass(frozen=True)
class Run:
    t: list[float]
    measured: list[list[float]]
    feedforward: list[list[float]]
    cycle_start: list[bool]
    contact: list[bool]
    period: float


def load_run() -> Run:
    t, meas, ff, start, contact = [], [], [], [], []
    with RUN.open() as f:
        for row in csv.DictReader(f):
            t.append(float(row["t"]))
            meas.append([float(row[f"i_{j}"]) for j in range(1, N + 1)])
            ff.append([float(row[f"idm_{j}"]) for j in range(1, N + 1)])
            start.append(row["cycle_start"] == "1")
            contact.append(row["contact"] == "1")
    return Run(t, meas, ff, start, contact, t[1] - t[0])


def config(tmp: Path) -> RobotConfig:
    return virtual_config(tmp, private_channel("bench-fuzz"))


def std(ident: int, data: bytes | bytearray, t: float) -> can.Message:
    """A classic data frame with an 11-bit ID (python-can's default is 29-bit)."""
    return can.Message(arbitration_id=ident, is_extended_id=False, data=data, timestamp=t)


class Fuzzer:
    """Makes the fuzz frames of one kind for the cycle being sent."""

    def __init__(self, kind: str, cfg: RobotConfig, seed: int) -> None:
        self.kind = kind
        self.rnd = random.Random(seed)
        self.codec = cfg.codec()
        layout = self.codec.layout
        self.ids = [s.frame_id for s in layout.slots]
        self.armed_slot = next(s.index for s in layout.slots if s.has_armed)
        self.history: deque[can.Message] = deque(maxlen=2 * 4 * 250)  # 2 s of robot frames

    def frames(
        self, counter: int, t: float, genuine: list[can.Message], rate: float
    ) -> list[can.Message]:
        """``rate`` frames per cycle on average (a fraction: that chance of one)."""
        self.history.extend(genuine)
        make = getattr(self, f"_{self.kind}")
        n = int(rate) + (self.rnd.random() < rate - int(rate))
        return [make(counter, t) for _ in range(n)]

    def _reject(self, counter: int, t: float) -> can.Message:
        r = self.rnd
        ident = r.choice(self.ids)
        data = bytes(r.getrandbits(8) for _ in range(8))
        variant = r.randrange(5)
        if variant == 0:  # wrong DLC
            return std(ident, data[: r.randrange(8)], t)
        if variant == 1:  # remote frame
            return can.Message(
                arbitration_id=ident, is_extended_id=False, is_remote_frame=True, dlc=8, timestamp=t
            )
        if variant == 2:  # CAN FD
            return can.Message(
                arbitration_id=ident, is_extended_id=False, is_fd=True, data=data * 2, timestamp=t
            )
        if variant == 3:  # a 29-bit ID with our number
            return can.Message(arbitration_id=ident, is_extended_id=True, data=data, timestamp=t)
        unknown = r.choice([i for i in range(0x700) if i not in self.ids and i not in KEEP_OFF])
        return std(unknown, data, t)

    def _replay(self, counter: int, t: float) -> can.Message:
        old = self.rnd.choice(self.history)
        return std(old.arbitration_id, old.data, t)

    def _random(self, counter: int, t: float) -> can.Message:
        r = self.rnd
        data = bytes(r.getrandbits(8) for _ in range(8))
        return std(r.choice(self.ids), data, t)

    def _error(self, counter: int, t: float) -> can.Message:
        r = self.rnd
        data = bytes(r.getrandbits(8) for _ in range(8))
        return can.Message(
            arbitration_id=r.getrandbits(9), is_error_frame=True, data=data, timestamp=t
        )

    def _armed(self, counter: int, t: float) -> can.Message:
        r = self.rnd
        ff = [r.uniform(-5.0, 5.0) for _ in range(N)]
        msgs = self.codec.encode_cycle([0.0] * N, ff, counter=counter, armed=False, t=t)
        return msgs[self.armed_slot]


# The daemon's own frames and the command frame are not fuzzed here (the command frame's E2E
# has its own tests; a fuzzed RESET would be the PLC's job).
KEEP_OFF = (0x080, 0x0A0, 0x1A0, 0x1A1)


def robot(run: Run, loops: int) -> Iterator[tuple[int, float, int]]:
    """(cycle, bench time, row of the run) over ``loops`` loops."""
    k = 0
    span = run.t[-1] + run.period
    for loop in range(loops):
        for i, t in enumerate(run.t):
            yield k, loop * span + t, i
            k += 1


def contacts(run: Run, loops: int) -> list[tuple[float, float]]:
    """[onset, end] of each contact, in bench time (a contact does not run on into the next
    loop)."""
    out: list[tuple[float, float]] = []
    for _, t, i in robot(run, loops):
        if run.contact[i]:
            going_on = i > 0 and run.contact[i - 1]
            out.append((out.pop()[0] if going_on else t, t))
    return out


def fuzz_run(kind: str | None, loops: int, rate: float = RATE, seed: int = 1) -> dict[str, Any]:
    run = load_run()
    with tempfile.TemporaryDirectory() as tmp:
        cfg = config(Path(tmp))
        codec = cfg.codec()
        protocol = cfg.protocol_frames()
        stops: list[tuple[float, StopReason]] = []
        now = 0.0

        def record_stop(msg: can.Message) -> None:
            if msg.arbitration_id == protocol.stop.frame_id and msg.data[1] >> 4 == 0:
                stops.append((now, protocol.decode_stop(msg).reason))

        # Unfiltered: the fuzz frames with IDs of no message must reach the codec.
        rig = LockStep(cfg, persist=False, on_send=record_stop, filtered=False)
        daemon = rig.start(0.0)
        plc = rig.controller
        fuzzer = Fuzzer(kind, cfg, seed) if kind else None
        rnd = random.Random(seed + 1000)
        reset_at: float | None = None
        cmd_counter = 0
        robot_frames = fuzz_frames = 0
        latched_at_onset: list[bool] = []
        windows = contacts(run, loops)
        next_window = 0
        logging.getLogger("vcs_edge").setLevel(logging.CRITICAL)  # counted, not printed
        busy = 0.0  # time inside the rig
        with rig:
            for k, t, i in robot(run, loops):
                now = t
                genuine = codec.encode_cycle(run.measured[i], run.feedforward[i], counter=k,
                                             armed=True, cycle_start=run.cycle_start[i], t=t)
                frames = list(genuine)
                if fuzzer is not None:
                    extra = fuzzer.frames(k % 64, t, genuine, rate)
                    for msg in extra:
                        if fuzzer.kind == "armed":
                            frames.insert(0, msg)  # before the genuine frames
                        else:
                            frames.insert(rnd.randrange(len(frames) + 1), msg)
                    fuzz_frames += len(extra)
                robot_frames += len(genuine)
                if next_window < len(windows) and t >= windows[next_window][0]:
                    latched_at_onset.append(daemon.state.name in ("COLLISION", "FAULT"))
                    next_window += 1
                n_stops = len(stops)
                t0 = time.perf_counter()
                for msg in frames:
                    plc.send(msg)
                rig.pump(t)
                busy += time.perf_counter() - t0
                if len(stops) > n_stops:
                    reset_at = t + RESET_AFTER_S
                if reset_at is not None and t >= reset_at:
                    cmd_counter = (cmd_counter + 1) % 16
                    reset = protocol.encode_command(Command(CommandCode.RESET, 0, cmd_counter))
                    reset.timestamp = t
                    plc.send(reset)
                    rig.pump(t)
                    reset_at = None
                while plc.recv(0) is not None:  # the daemon's own frames: read, not kept
                    pass
            daemon.shutdown(now)
    caught = covered = 0
    for (onset, end), latched in zip(windows, latched_at_onset, strict=True):
        inside = [r for s, r in stops if onset <= s <= end + 0.1]
        hit = StopReason.COLLISION in inside
        caught += hit
        covered += hit or latched or bool(inside)
    false_stops = sum(
        r is StopReason.COLLISION and not any(a <= s <= b + 0.1 for a, b in windows)
        for s, r in stops
    )
    faults = Counter(r.name for _, r in stops if r is not StopReason.COLLISION)
    return {
        "kind": kind or "none",
        "rate_per_cycle": rate if kind else 0.0,
        "robot_s": loops * len(run.t) * run.period,
        "contacts": len(windows),
        "caught": caught,
        "covered": covered,
        "false_stops": false_stops,
        "faults": dict(sorted(faults.items())),
        "fuzz_frames": fuzz_frames,
        "robot_frames": robot_frames,
        "frames_per_s": (fuzz_frames + robot_frames) / busy,
        "counts": {
            k: v
            for k, v in sorted(daemon.counts.items())
            if k.startswith(
                ("fault_", "frame_conflicts", "error_frames", "time_", "reset_", "suspect_")
            )
        },
        "rejected": daemon.pipeline.rejected_total,
    }


def loops_for(frames: int) -> int:
    run = load_run()
    return max(1, -(-frames // (RATE * len(run.t))))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.fuzz", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="2·10^4 fuzz frames of each kind")
    ap.add_argument("--frames", type=int, default=1_000_000, help="fuzz frames of each kind")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    frames = 20_000 if args.quick else args.frames
    loops = loops_for(frames)
    node_loops = 2 if args.quick else 20  # 30 s or 300 s of robot time
    jobs: list[tuple[str | None, int, float]] = [(None, loops, 0.0)]
    jobs += [(kind, loops, float(RATE)) for kind in KINDS]
    # The red team's cases at their own rates: a faulty node at 10 frames/s, one spoofed
    # Armed = 0 frame per cycle.
    jobs += [("random", node_loops, 10.0 * load_run().period), ("armed", node_loops, 1.0)]
    results = fan_out(fuzz_run, jobs, args.workers)
    print("the box run in a loop (one contact per 15 s); rate = fuzz frames per control cycle")
    print(f"{'kind':8} {'rate':>5} {'robot s':>7} {'caught':>8} {'covered':>8} {'false':>6}"
          f" {'fuzz':>9} {'frames/s':>9}  faults")
    for r in results:
        n = r["contacts"]
        faults = ", ".join(f"{k} {v}" for k, v in r["faults"].items()) or "-"
        print(
            f"{r['kind']:8} {r['rate_per_cycle']:>5.2f} {r['robot_s']:>7.0f}"
            f" {r['caught']:>4}/{n:<3} {r['covered']:>4}/{n:<3} {r['false_stops']:>6}"
            f" {r['fuzz_frames']:>9} {r['frames_per_s']:>9.0f}  {faults}"
        )
    if not args.quick:
        args.out.write_text(json.dumps({"runs": results}, indent=1) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
