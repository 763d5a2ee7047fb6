"""Body → performer slot binding: stable ids, left-to-right filling, hold then release."""

import doctest

import pytest

from kinect_retarget.core import slots
from kinect_retarget.core.slots import SlotBinder
from kinect_retarget.errors import ConfigError


def test_doctests():
    assert doctest.testmod(slots).failed == 0


def test_new_bodies_fill_left_to_right():
    b = SlotBinder(6)
    u = b.update(0.0, [("b", 1.0), ("a", -1.0), ("c", 0.2)])
    assert b.body_ids() == ["a", "c", "b", None, None, None]
    assert u.bound == {0: "a", 1: "c", 2: "b"}
    assert set(u.live) == {0, 1, 2}


def test_binding_is_stable_when_people_cross():
    b = SlotBinder(2)
    b.update(0.0, [("a", -0.5), ("b", 0.5)])
    # They swap places: the ids keep their slots.
    for k in range(10):
        x = -0.5 + k * 0.1
        b.update(0.1 * (k + 1), [("a", x), ("b", -x)])
    assert b.body_ids() == ["a", "b"]


def test_newcomer_takes_nearest_free_slot_to_its_rank():
    b = SlotBinder(4)
    b.update(0.0, [("a", 0.0)])
    assert b.body_ids() == ["a", None, None, None]
    # "n" stands right of "a": its rank is 1, slot 1 is free.
    b.update(0.1, [("a", 0.0), ("n", 0.8)])
    assert b.body_ids() == ["a", "n", None, None]
    # "m" stands left of everybody: rank 0, slot 0 is taken, the nearest free is 2.
    b.update(0.2, [("a", 0.0), ("n", 0.8), ("m", -1.0)])
    assert b.body_ids() == ["a", "n", "m", None]


def test_lost_body_holds_then_releases():
    b = SlotBinder(2, release_after=1.0)
    b.update(0.0, [("a", 0.0)])
    u = b.update(0.5, [])
    assert b.body_ids() == ["a", None]
    assert b[0].holding and not u.released
    u = b.update(1.0, [])
    assert b.body_ids() == ["a", None]
    u = b.update(1.6, [])
    assert u.released == {0: "a"}
    assert b.body_ids() == [None, None]


def test_body_returning_in_time_keeps_its_slot():
    b = SlotBinder(3, release_after=1.0)
    b.update(0.0, [("a", -1.0), ("b", 1.0)])
    b.update(0.5, [("b", 1.0)])
    u = b.update(0.9, [("a", -1.0), ("b", 1.0), ("c", -2.0)])
    assert b.body_ids() == ["a", "b", "c"]
    assert u.bound == {2: "c"}


def test_released_slot_goes_to_the_next_newcomer():
    b = SlotBinder(1, release_after=0.2)
    b.update(0.0, [("a", 0.0)])
    u = b.update(0.1, [("z", 0.0)])
    assert u.unbound_bodies == ["z"]
    u = b.update(0.5, [("z", 0.0)])
    assert u.released == {0: "a"} and u.bound == {0: "z"}


def test_more_bodies_than_slots_are_left_unbound():
    b = SlotBinder(2)
    u = b.update(0.0, [(str(i), float(i)) for i in range(6)])
    assert b.body_ids() == ["0", "1"]
    assert sorted(u.unbound_bodies) == ["2", "3", "4", "5"]


def test_clock_going_back_does_not_release_everyone():
    b = SlotBinder(1, release_after=1.0)
    b.update(10.0, [("a", 0.0)])
    b.update(0.0, [])  # a looping replay starts over
    assert b.body_ids() == ["a"]
    b.update(0.5, [])
    assert b.body_ids() == ["a"]


def test_nan_lateral_position_still_binds():
    b = SlotBinder(2)
    b.update(0.0, [("a", float("nan")), ("b", 1.0)])
    assert set(b.body_ids()) == {"a", "b"}


def test_meta_and_resize():
    b = SlotBinder(3)
    b.update(0.0, [("a", 0.0), ("b", 1.0)])
    assert b.to_meta() == {"0": "a", "1": "b"}
    b.resize(1)
    assert b.body_ids() == ["a"]
    b.reset()
    assert b.body_ids() == [None]


@pytest.mark.parametrize("n", [-1, 7, 2.5])
def test_bad_slot_count_is_refused(n):
    with pytest.raises(ConfigError, match="performer slots"):
        SlotBinder(n)


def test_bad_timeout_and_clock_are_refused():
    with pytest.raises(ConfigError, match="release timeout"):
        SlotBinder(2, release_after=float("nan"))
    with pytest.raises(ConfigError, match="clock"):
        SlotBinder(2).update(float("inf"), [])
