"""The budget of rebuild time on the thread that takes thrust (beck_monitor.core.pacing)."""

import random

import pytest

from beck_monitor.core.pacing import RebuildPacer


def test_a_stream_that_needs_less_than_the_share_is_never_paced_by_its_jitter():
    # 200 Hz of payload, 1.8 ms rebuilds (36 % of the thread), each message up to 2 ms early
    # or late: a rest as long as each rebuild would have held back every message that came
    # less than 1.8 ms after the rebuild before it ended (about one in six here).
    pacer = RebuildPacer()  # the node's
    rng = random.Random(7)
    free = 0.0  # when the thread is free again
    rested = 0
    for k in range(2000):
        arrival = 0.005 * k + rng.uniform(-0.002, 0.002)
        start = max(arrival, free)
        rested += start < free + 0.0018 and k > 0
        assert pacer.wait(start) == 0.0
        pacer.spent(start, start + 0.0018)
        free = start + 0.0018
    assert rested > 200  # what the old rule would have paced


@pytest.mark.parametrize('share', [0.25, 0.5, 1.0])
def test_a_flood_settles_at_the_share(share):
    pacer = RebuildPacer(share=share, burst=0.004)
    now, busy = 0.0, 0.0
    for _ in range(5000):
        now += pacer.wait(now)  # the next message is always there
        pacer.spent(now, now + 0.002)
        now += 0.002
        busy += 0.002
    assert busy / now == pytest.approx(share, rel=0.01)


def test_after_a_quiet_spell_about_twice_the_burst_runs_back_to_back():
    pacer = RebuildPacer(share=0.5, burst=0.004)
    now = 10.0  # quiet since the start: the budget is full, never more
    run = 0.0
    while pacer.wait(now) == 0.0:
        pacer.spent(now, now + 0.0015)
        now += 0.0015
        run += 0.0015
    # The budget refills at half the rate it is spent: 4 ms lasts about 8 ms of rebuilds.
    assert 0.008 - 0.0015 <= run <= 0.008 + 0.0015
    # Then the flood's pace: a rest about as long as a rebuild.
    assert 0.0 < pacer.wait(now) <= 0.0015


def test_a_rebuild_longer_than_the_budget_rests_as_long_as_the_share_asks():
    pacer = RebuildPacer(share=0.5, burst=0.0)
    pacer.spent(0.0, 0.010)
    # 10 ms spent, 5 ms refilled meanwhile: 5 ms owed, repaid at half speed.
    assert pacer.wait(0.010) == pytest.approx(0.010)
    assert pacer.wait(0.015) == pytest.approx(0.005)
    assert pacer.wait(0.020) == 0.0


def test_the_nodes_budget_lets_no_second_long_rebuild_follow_a_first():
    # Two rebuilds just under the inline budget (10 ms) back to back would hold thrust for
    # 20 ms: after one, the node's budget makes the next wait.
    pacer = RebuildPacer()
    pacer.spent(10.0, 10.0079)
    assert pacer.wait(10.0079) > 0.0


@pytest.mark.parametrize('share, burst', [(0.0, 0.004), (1.5, 0.004), (0.5, -1.0)])
def test_a_budget_that_means_nothing_is_refused(share, burst):
    with pytest.raises(ValueError):
        RebuildPacer(share=share, burst=burst)


def test_a_preempted_rebuild_costs_its_processor_time_not_its_wall_time():
    # 2 ms of work stretched to 12 ms by other processes: the thread was no busier than for a
    # rebuild that ran at once, so the next payload's rebuild is not held back.
    pacer, charged = RebuildPacer(), RebuildPacer()
    pacer.spent(0.0, 0.012, cost=0.002)
    charged.spent(0.0, 0.012)  # wall time: about 7 ms more before the next may start
    assert pacer.wait(0.012) == 0.0
    assert charged.wait(0.012) > 0.005
    # A cost that is not a number counts as the whole interval.
    unknown = RebuildPacer()
    unknown.spent(0.0, 0.012, cost=float('nan'))
    assert unknown.wait(0.012) == pytest.approx(charged.wait(0.012))


@pytest.mark.parametrize('stretch', [1.0, 1.25, 3.0])
def test_a_flood_of_preempted_rebuilds_still_rests_between_them(stretch):
    # Time spent preempted does not fill the budget: rebuilds stretched s times take
    # s / (s + 1) of the wall time at the node's share, and each is followed by a rest.
    pacer = RebuildPacer()
    start = now = 1.0
    busy = 0.0
    for _ in range(5000):
        rest = pacer.wait(now)
        now += rest
        pacer.spent(now, now + stretch * 0.002, cost=0.002)
        now += stretch * 0.002
        busy += stretch * 0.002
    assert rest > 0.0
    assert busy / (now - start) == pytest.approx(stretch / (stretch + 1.0), rel=0.01)
