"""Every message of both shipped DBCs survives encode -> decode within one scale step."""

from __future__ import annotations

import math

import pytest
from cantools.database.can import Message
from hypothesis import given, settings
from hypothesis import strategies as st

from vcs_edge.frames import Codec, Pairer, default_spec, load_database
from vcs_edge.frames.spec import DEFAULT_MAX_JOINTS

from .conftest import CIA402_DBC, CIA_RATED_A, DEFAULT_DBC, SHIPPED_MESSAGES, cia402_spec, raw_range


def physical_values(message: Message) -> st.SearchStrategy[dict[str, float]]:
    fields = {}
    for s in message.signals:
        raw_lo, raw_hi = raw_range(s)
        lo = s.minimum if s.minimum is not None else s.offset + s.scale * raw_lo
        hi = s.maximum if s.maximum is not None else s.offset + s.scale * raw_hi
        fields[s.name] = st.floats(min_value=lo, max_value=hi, allow_nan=False)
    return st.fixed_dictionaries(fields)


@pytest.mark.parametrize("message", SHIPPED_MESSAGES)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_round_trip_within_scale(message: Message, data: st.DataObject) -> None:
    values = data.draw(physical_values(message))
    payload = message.encode(values, scaling=True, strict=True)
    assert len(payload) == message.length
    back = message.decode(payload, decode_choices=False, scaling=True)
    assert isinstance(back, dict)
    assert back.keys() == values.keys()
    for s in message.signals:
        got = back[s.name]
        assert isinstance(got, int | float)
        assert math.isclose(got, values[s.name], abs_tol=abs(s.scale) / 2 + 1e-9), s.name


@settings(max_examples=100, deadline=None)
@given(
    n=st.integers(1, DEFAULT_MAX_JOINTS),
    data=st.data(),
)
def test_default_protocol_cycle_round_trip(n: int, data: st.DataObject) -> None:
    codec = Codec(load_database(DEFAULT_DBC), default_spec(n))
    amps = st.floats(-40.955, 40.955, allow_nan=False)
    measured = data.draw(st.lists(amps, min_size=n, max_size=n))
    feedforward = data.draw(st.lists(amps, min_size=n, max_size=n))
    counter = data.draw(st.integers(0, 63))
    armed, start = data.draw(st.booleans()), data.draw(st.booleans())
    frames = codec.encode_cycle(
        measured, feedforward, counter=counter, armed=armed, cycle_start=start, t=1.0
    )
    pairer = Pairer(codec.layout)
    samples = [s for f in frames if (s := pairer.push(codec.decode(f))) is not None]
    assert len(samples) == 1
    sample = samples[0]
    assert sample.measured == pytest.approx(measured, abs=0.0025 + 1e-9)
    assert sample.feedforward == pytest.approx(feedforward, abs=0.0025 + 1e-9)
    assert (sample.counter, sample.armed, sample.cycle_start) == (counter, armed, start)


@settings(max_examples=50, deadline=None)
@given(data=st.data())
def test_cia402_cycle_round_trip(data: st.DataObject) -> None:
    codec = Codec(load_database(CIA402_DBC), cia402_spec())
    measured = [data.draw(st.floats(-30 * r, 30 * r, allow_nan=False)) for r in CIA_RATED_A]
    feedforward = [data.draw(st.floats(-30 * r, 30 * r, allow_nan=False)) for r in CIA_RATED_A]
    pairer = Pairer(codec.layout)
    frames = codec.encode_cycle(measured, feedforward)
    samples = [s for f in frames if (s := pairer.push(codec.decode(f))) is not None]
    assert len(samples) == 1
    step = [r / 1000 / 2 + 1e-9 for r in CIA_RATED_A]  # half of one per mille of rated current
    for got, want, tol in zip(samples[0].measured, measured, step, strict=True):
        assert abs(got - want) <= tol
    for got, want, tol in zip(samples[0].feedforward, feedforward, step, strict=True):
        assert abs(got - want) <= tol
