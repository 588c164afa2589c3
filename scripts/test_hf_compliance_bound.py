"""Tests of scripts/hf_compliance_bound.py on hand-made recordings (no simulator needed).

Run by .ci/run with the crowdsim binding's pytest suite: `python -m pytest -q scripts`.
"""

import importlib.util
import pathlib

import numpy as np

_spec = importlib.util.spec_from_file_location(
    "hf_compliance_bound", pathlib.Path(__file__).with_name("hf_compliance_bound.py")
)
hcb = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(hcb)

DT = 0.25
USER_SPEED = 0.7


def recording(steps, social=0.4, limit=lambda k: 1.0, walker_offset=None, user_speed=USER_SPEED):
    """A user walking along +x from the origin, met at step 1, feedback from step 3; optionally one
    pedestrian walking beside the user at `walker_offset`."""
    rows, agents = {}, {}
    for k in range(steps + 1):
        ux = user_speed * DT * k
        agents[k] = [
            {"kind": "robot", "px": str(-1.0), "py": "0", "vx": "0", "vy": "0"},
            {"kind": "user", "px": str(ux), "py": "0", "vx": str(user_speed), "vy": "0"},
        ]
        if walker_offset is not None:
            dx, dy = walker_offset
            agents[k].append({"kind": "human", "px": str(ux + dx), "py": str(dy), "vx": str(user_speed), "vy": "0"})
        if k == 0:
            continue
        rows[k] = {
            "social_distance_m": str(social),
            "max_speed": str(limit(k)),
            "follow_distance_m": "1.0",
            "after_feedback": "1" if k >= 3 else "0",
            "follow_required": "1",
            **{rule: "1" for rule in ("distance", "speed", "norm", "follow")},
        }
    return rows, agents


def bound_of(rows, agents):
    best, actual = hcb.bound(rows, agents, 0.1, 0.3, 0.3, DT)
    return best, actual


def test_shifted_max_takes_the_largest_value_within_the_radius():
    v = np.full((7, 7), -np.inf)
    v[3, 5] = 2.0
    out = hcb.shifted_max(v, 0.2, 0.1)
    assert out[3, 3] == 2.0 and out[3, 4] == 2.0 and out[2, 4] == 2.0
    assert out[3, 2] == -np.inf, "three cells away is out of reach"


def test_an_open_floor_lets_every_step_comply():
    best, actual = bound_of(*recording(12))
    assert best == 1.0
    assert actual == 1.0


def test_a_pedestrian_walking_beside_the_user_leaves_no_place_far_enough_from_them():
    # The pedestrian keeps 0.8 m to the user's left; every point of the follow band is within
    # 2.5 m of them, so a social distance of 2.5 m cannot be kept anywhere a follower may be.
    best, _ = bound_of(*recording(12, social=2.5, walker_offset=(0.0, 0.8)))
    assert best == 0.0
    # At 0.4 m the band has room.
    best, _ = bound_of(*recording(12, social=0.4, walker_offset=(0.0, 0.8)))
    assert best == 1.0


def test_a_speed_limit_well_below_the_users_pace_makes_a_follower_fall_out_of_the_band():
    # From step 3 the robot may not go faster than 0.5 m/s while the user walks 1.4 m/s. Grid rounding
    # lets a compliant move reach 2 x 0.07 m farther than the limit allows (the bound errs high), so
    # the user has to be this much faster for the band to be left; speeding steps (up to v_pref)
    # catch up but do not count.
    best, _ = bound_of(*recording(60, limit=lambda k: 0.5 if k >= 3 else 1.0, user_speed=1.4))
    assert 0.1 < best < 0.9, best
