"""bench.fuzz on one loop of the box run: what it reports is what the daemon did."""

from __future__ import annotations

from bench.fuzz import KINDS, Fuzzer, config, fuzz_run, load_run


def test_without_fuzz_the_box_is_caught_and_nothing_else_stops():
    r = fuzz_run(None, 1)
    assert (r["contacts"], r["caught"], r["covered"], r["false_stops"]) == (1, 1, 1, 0)
    assert r["faults"] == {} and r["fuzz_frames"] == 0
    assert r["robot_frames"] == 4 * len(load_run().t)


def test_frames_the_daemon_must_refuse_change_nothing():
    r = fuzz_run("reject", 1)
    assert (r["caught"], r["false_stops"], r["faults"]) == (1, 0, {})
    assert r["rejected"] == r["fuzz_frames"] > 0


def test_random_payloads_fail_the_e2e_crc_but_about_one_in_256():
    """What passes the CRC can pollute a cycle (bench.fuzz counts those false stops); the
    rest is refused and the contact is caught."""
    r = fuzz_run("random", 1)
    assert r["caught"] == 1
    assert 0.99 * r["fuzz_frames"] <= r["rejected"] < r["fuzz_frames"]


def test_a_spoofed_disarm_is_a_foreign_tx_fault_and_the_contact_is_covered():
    r = fuzz_run("armed", 1, rate=1.0)
    assert r["faults"].get("FAULT_FOREIGN_TX", 0) >= 1
    assert r["covered"] == 1 and r["false_stops"] == 0
    assert r["counts"]["frame_conflicts"] >= 3


def test_every_kind_makes_frames_of_its_own(tmp_path):
    cfg = config(tmp_path)
    genuine = cfg.codec().encode_cycle([0.0] * 6, [0.0] * 6, counter=1, t=0.0)
    for kind in KINDS:
        frames = Fuzzer(kind, cfg, 1).frames(1, 0.0, genuine, 3.0)
        assert len(frames) == 3
        if kind == "error":
            assert all(f.is_error_frame for f in frames)
        if kind == "armed":
            assert all(cfg.codec().decode(f).armed is False for f in frames)
