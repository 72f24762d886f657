"""Contact models of the epsilon label (hard / soft / auto) and per-contact epsilon settings."""

import dataclasses
import math

import numpy as np
import pytest

import nearcontact as nc
from nearcontact.errors import GraspError
from nearcontact.grasp.contact_model import (
    contact_parameters,
    declares_contacts,
    mattress_patch_radius,
)
from nearcontact.grasp.contacts import Contacts, GraspInputError
from nearcontact.grasp.quality import EpsilonSettings, epsilon, epsilon_batch

RNG = np.random.default_rng(3)
P = RNG.normal(size=(5, 3)) * 0.03
N = -P / np.linalg.norm(P, axis=1)[:, None]
KW = dict(center=np.zeros(3), torque_scale=1 / 0.05)
# two opposite point contacts: no torque about the line joining them
PINCH_P = np.array([[0.0, 0.03, 0.0], [0.0, -0.03, 0.0]])
PINCH_N = np.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])


@pytest.mark.parametrize("soft", [False, True])
def test_per_contact_arrays_equal_the_scalar_path_when_uniform(soft):
    a = epsilon(P, N, mu=0.5, soft=soft, **KW)
    b = epsilon(P, N, mu=np.full(5, 0.5), soft=np.full(5, soft), **KW)
    assert a.reason == b.reason == "ok"
    assert a.value == pytest.approx(b.value, rel=1e-12)


def test_soft_pinch_resists_torsion_hard_pinch_does_not():
    hard = epsilon(PINCH_P, PINCH_N, mu=1.0, **KW)
    one_soft = epsilon(PINCH_P, PINCH_N, mu=1.0, soft=np.array([True, False]), **KW)
    both = epsilon(PINCH_P, PINCH_N, mu=1.0, soft=True, **KW)
    assert hard.reason == "degenerate_hull"
    assert one_soft.reason == both.reason == "ok"
    assert 0 < one_soft.value < both.value


def test_per_contact_friction_is_monotone_and_validated():
    lo = epsilon(P, N, mu=np.full(5, 0.4), **KW).value
    mixed = epsilon(P, N, mu=np.array([1.0, 0.4, 0.4, 0.4, 0.4]), **KW).value
    hi = epsilon(P, N, mu=np.full(5, 1.0), **KW).value
    assert lo <= mixed <= hi and lo < hi
    with pytest.raises(GraspInputError):
        epsilon(P, N, mu=np.full(4, 0.4), **KW)
    with pytest.raises(GraspError):
        epsilon(P, N, mu=np.array([0.4, -1, 0.4, 0.4, 0.4]), **KW)


def test_mattress_patch_radius_is_graspits_formula():
    # delta = sqrt(F h / (E pi R)), a = sqrt(2 delta R): 5 N, 3 mm, 1.5 MPa, 20 mm
    delta = math.sqrt(5.0 * 0.003 / (1.5e6 * math.pi * 0.02))
    assert mattress_patch_radius(1.5e6) == pytest.approx(math.sqrt(2 * delta * 0.02))
    assert mattress_patch_radius(1.5e6) == pytest.approx(0.0040, abs=5e-5)
    assert mattress_patch_radius(1.5e6, 0.06) > mattress_patch_radius(1.5e6)
    with pytest.raises(GraspError):
        mattress_patch_radius(0.0)


def test_builtin_declarations_match_graspit_body_files():
    from nearcontact.hands.loading import builtin_declares_contacts, hand_names

    pr2 = nc.load_hand("pr2")
    mats = {lk.name: (lk.material, lk.youngs) for lk in pr2.links}
    assert mats["l_finger_pad"] == mats["r_finger_pad"] == ("rubber", 1.5e6)
    assert mats["palm"] == mats["l_finger"] == ("plastic", None)
    for name in hand_names():
        assert builtin_declares_contacts(name) == declares_contacts(nc.load_hand(name)), name
    assert not declares_contacts(nc.load_hand("barrett"))


def test_contact_parameters_per_link_on_the_pr2():
    pr2 = nc.load_hand("pr2")
    pad, palm = pr2.link_names.index("l_finger_pad"), pr2.link_names.index("palm")
    c = Contacts(P[:2], N[:2], np.array([pad, palm]))
    kw = contact_parameters(pr2, c, model="auto", mu=0.4)
    np.testing.assert_array_equal(kw["mu"], [1.0, 0.4])  # rubber / plastic on wood
    np.testing.assert_array_equal(kw["soft"], [True, False])
    assert kw["torsional_mu"][0] == pytest.approx(1.0 * 8 * mattress_patch_radius(1.5e6) / 15)
    assert contact_parameters(pr2, c, model="hard", mu=0.4) == {"mu": 0.4}
    assert contact_parameters(pr2, c, model="soft", mu=0.4) == {"mu": 0.4, "soft": True}
    barrett = nc.load_hand("barrett")
    assert contact_parameters(barrett, Contacts(P, N, 1), model="auto", mu=0.4) == {"mu": 0.4}
    with pytest.raises(GraspError):
        contact_parameters(pr2, c, model="elastic", mu=0.4)


@pytest.fixture(scope="module")
def pr2_sphere():
    """A real PR2 closing on a sphere centred between the pads (both pads touch it)."""
    hand = nc.load_hand("pr2")
    obj = nc.prepare_object("sphere-s")
    T = np.eye(4)
    T[2, 3] = -0.075  # the sphere's centre at the pads' height in the hand frame
    q0 = hand.open_configuration()
    res = nc.close_hand(hand, obj, T[None], q0[None])
    return hand, obj, res, T, q0


def test_auto_scores_rubber_pads_as_soft_rubber_contacts(pr2_sphere):
    hand, obj, res, _, _ = pr2_sphere
    c = res.contacts[0]
    pads = {hand.link_names.index(n) for n in ("l_finger_pad", "r_finger_pad")}
    assert set(np.asarray(c.link).tolist()) == pads
    kw = dict(center=obj.center_of_mass, torque_scale=1 / obj.max_radius)
    hard, soft, auto = (
        epsilon_batch(res.contacts, contact=m, hand=hand, **kw)[0] for m in ("hard", "soft", "auto")
    )
    assert hard.reason == soft.reason == auto.reason == "ok"
    assert hard.value < soft.value < auto.value  # torsion, then rubber friction 1.0
    by_hand = epsilon(
        c.points, c.normals, **contact_parameters(hand, c, model="auto", mu=0.4), **kw
    )
    assert by_hand.value == auto.value
    with pytest.raises(GraspError):
        epsilon_batch(res.contacts, contact="auto", **kw)


def test_epsilon_settings_contact_is_checked_and_reaches_expected_epsilon(pr2_sphere):
    hand, obj, _, T, q0 = pr2_sphere
    with pytest.raises(GraspError):
        EpsilonSettings(contact="rubber")
    assert "contact" not in EpsilonSettings(contact="auto").as_kwargs()
    noise = dataclasses.replace(
        nc.NoiseModel.for_hand(hand), n_translations=2, n_orientations=4, n_joint=0
    )
    runs = {
        c: nc.expected_epsilon(
            hand,
            obj,
            T,
            q0,
            noise,
            epsilon_settings=EpsilonSettings(contact=c),
        )
        for c in ("hard", "auto")
    }
    assert runs["auto"].mean > runs["hard"].mean
    np.testing.assert_array_equal(runs["auto"].T_object_hand, runs["hard"].T_object_hand)
