"""ros/inputs.py TickInputs: the per-topic store of samples by tick that every node reads
(lockstep: the sample of exactly tick k; realtime: the newest)."""

from __future__ import annotations

from coil_deploy.ros.inputs import TickInputs


def test_in_order_samples_keep_the_newest_ones():
    store = TickInputs(keep=4)
    for k in range(10):
        store.put(k, f'sample {k}')
    assert sorted(store.by_tick) == [6, 7, 8, 9]
    assert store.get(5) is None and store.get(6) == 'sample 6'
    assert store.latest() == 'sample 9'


def test_a_resent_sample_takes_no_second_place():
    store = TickInputs(keep=3)
    for k in (1, 2, 2, 2, 3):
        store.put(k, k)
    assert sorted(store.by_tick) == [1, 2, 3] and store.latest() == 3


def test_the_newest_sample_survives_a_late_burst_of_older_ones():
    # Found in a realtime graph run: after a foreign-writer break the supervisor takes every
    # writer's samples, and a burst of older stamps arrived after the newest. Evicted by
    # arrival order, the newest was dropped while still ``latest_tick``: latest() raised
    # KeyError and the supervisor process died (exit 1).
    store = TickInputs(keep=4)
    store.put(100, 'newest')
    for k in range(1, 10):                  # more older samples than the store keeps
        store.put(k, f'old {k}')
        assert store.latest() == 'newest'
    assert len(store.by_tick) == 4
    assert 100 in store.by_tick
    store.put(101, 'newer')
    assert store.latest() == 'newer' and len(store.by_tick) == 4
