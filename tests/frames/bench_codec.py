"""Decode cost per frame: raw cantools vs the vcs-edge codec (a script, not a test).

Run from the repo root:  PYTHONPATH=. .venv/bin/python tests/frames/bench_codec.py [--joints 6]

Prints microseconds per frame, best of several repeats (the machine is shared, so the minimum is
the honest figure for the code itself).
"""

from __future__ import annotations

import argparse
import timeit
from pathlib import Path

from vcs_edge.frames import Codec, Pairer, default_spec, load_database

DBC = Path(__file__).resolve().parents[2] / "configs" / "vcs_edge.dbc"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--joints", type=int, default=6)
    parser.add_argument("--cycles", type=int, default=2000, help="cycles per repeat")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()

    db = load_database(DBC)
    codec = Codec(db, default_spec(args.joints))
    frames = []
    for k in range(args.cycles):
        amps = [((k * 7 + j * 13) % 4000 - 2000) * 0.005 for j in range(args.joints)]
        frames += codec.encode_cycle(amps, amps[::-1], counter=k, t=k * 1e-3)
    n = len(frames)
    by_id = {m.frame_id: m for m in db.messages}
    payloads = [(m.arbitration_id, bytes(m.data)) for m in frames]

    def db_decode_message() -> None:
        for fid, data in payloads:
            db.decode_message(fid, data)

    def message_decode_scaled() -> None:
        for fid, data in payloads:
            by_id[fid].decode(data, decode_choices=False, scaling=True)

    def message_decode_raw() -> None:
        for fid, data in payloads:
            by_id[fid].decode_simple(data, False, False)

    def codec_decode() -> None:
        decode = codec.decode
        for msg in frames:
            decode(msg)

    def codec_and_pairing() -> None:
        decode = codec.decode
        push = Pairer(codec.layout).push
        for msg in frames:
            push(decode(msg))

    cases = [
        ("cantools Database.decode_message (defaults)", db_decode_message),
        ("cantools Message.decode(choices=False, scaling=True)", message_decode_scaled),
        ("cantools Message.decode_simple(choices=False, scaling=False)", message_decode_raw),
        ("vcs-edge Codec.decode (checks + FramePart)", codec_decode),
        ("vcs-edge Codec.decode + Pairer.push", codec_and_pairing),
    ]
    print(f"{args.joints} joints, {len(codec.layout.slots)} frames/cycle, {n} frames per repeat")
    for name, fn in cases:
        best = min(timeit.repeat(fn, number=1, repeat=args.repeats))
        print(f"  {name:<62s} {best / n * 1e6:6.2f} us/frame")
    best = min(timeit.repeat(codec_and_pairing, number=1, repeat=args.repeats))
    print(f"  -> {n / best:,.0f} frames/s on one core for decode + pairing")


if __name__ == "__main__":
    main()
