"""StreamPairer: nearest partners within the tolerance, losses counted, memory bounded."""

from __future__ import annotations

from deftrack.sources.pairing import COLOR, DEPTH, Stamped, StreamPairer


def run(events, tolerance_s=0.02, max_pending=4):
    pairer = StreamPairer(tolerance_s, max_pending)
    pairs = []
    for stream, t in events:
        pairs += [(c.payload, d.payload) for c, d in pairer.push(stream, Stamped(t, f"{'cd'[stream]}{t}"))]
    pairs += [(c.payload, d.payload) for c, d in pairer.finish()]
    return pairs, pairer


def test_equal_streams_pair_one_to_one():
    events = [(s, i / 30) for i in range(5) for s in (DEPTH, COLOR)]
    pairs, pairer = run(events)
    assert len(pairs) == 5 and (pairer.unpaired_color, pairer.unpaired_depth) == (0, 0)
    assert all(c[1:] == d[1:] for c, d in pairs)


def test_a_closer_next_item_wins():
    # Colour at 0.000 and 0.015, depth at 0.014: depth belongs with the second colour.
    pairs, pairer = run([(COLOR, 0.0), (DEPTH, 0.014), (COLOR, 0.015)])
    assert pairs == [("c0.015", "d0.014")]
    assert (pairer.unpaired_color, pairer.unpaired_depth) == (1, 0)


def test_gaps_beyond_tolerance_are_counted():
    pairs, pairer = run([(COLOR, 0.0), (DEPTH, 0.05), (COLOR, 0.1), (DEPTH, 0.1)])
    assert pairs == [("c0.1", "d0.1")]
    assert (pairer.unpaired_color, pairer.unpaired_depth) == (1, 1)


def test_memory_is_bounded_when_one_stream_stops():
    """Colour stops after one frame; depth keeps coming: at most max_pending items wait."""
    pairer = StreamPairer(0.02, max_pending=3)
    list(pairer.push(COLOR, Stamped(0.0, "c")))
    for i in range(100):
        list(pairer.push(DEPTH, Stamped(0.001 + i / 30, f"d{i}")))
        assert sum(len(q) for q in pairer._queues) <= 4
    list(pairer.finish())
    assert (pairer.unpaired_color, pairer.unpaired_depth) == (0, 99)
