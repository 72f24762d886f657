"""Contact models of the epsilon label: hard point contacts, soft fingers, or the hand's own.

GraspIt! decides the contact type per pair of bodies (``addContacts`` in
``src/contactSetting.cpp``): with soft contacts on (``World::softContactsON``, true by
default) a contact is a ``SoftContact`` (friction ellipsoid with torsion about the normal)
when either body is *elastic*, i.e. its body file gives a Young's modulus (``<youngs>``,
``Body::loadFromXml``), and a ``PointContact`` (hard finger, friction cone) otherwise. The
friction is the static coefficient of the two bodies' materials (``Contact::updateCof``,
:data:`~nearcontact.grasp.materials.STATIC`). GraspIt!'s PR2 fingertips are ``rubber`` with
``<youngs>1500000`` (1.5 MPa); its palm and upper fingers are ``plastic``; the Barrett
links are ``wood`` (palm ``plastic``) and the Shadow links ``plastic``, none elastic.

Models (``label.contact`` of a dataset config, ``EpsilonSettings.contact``)
---------------------------------------------------------------------------
``'hard'``
    every contact a point contact with friction ``mu`` (the label before this option).
``'soft'``
    every contact a soft finger with friction ``mu`` and the default torsion of
    :func:`~nearcontact.grasp.quality.epsilon` (5 mm patch).
``'auto'``
    per link, as the hand declares it (:class:`~nearcontact.hands.model.Link` ``material``
    and ``youngs``, GraspIt!'s body-file fields): a link with a material gets the static
    coefficient of that material against the object's (:data:`OBJECT_MATERIAL`, wood:
    GraspIt!'s default body material, the one behind ``mu = 0.4``); a link with a Young's
    modulus makes soft contacts, their torsion ``mu * 8 a / 15`` (GraspIt!'s
    ``SoftContact::CalcContact_Mattress``) with the patch radius ``a`` of
    :func:`mattress_patch_radius`; an undeclared link makes point contacts with ``mu``.
    A hand that declares nothing (Barrett, Shadow, URDF / MJCF hands) is scored exactly as
    with ``'hard'``.

Not modelled: GraspIt! fits paraboloids to both surfaces around each contact and uses their
relative radii of curvature in the mattress model; here both radii are GraspIt!'s value for
flat-on-flat contacts (:data:`MATTRESS_FLAT_RADIUS`, 20 mm), the radius of its flat pads on a
cube face. On a sphere of radius ``R`` GraspIt! would use ``R`` (the patch grows as
``R ** 0.25``: 4.0 mm at 20 mm, 4.8 mm at 40 mm, 5.3 mm at 60 mm).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import GraspError
from .materials import MATERIALS, friction_coefficient

__all__ = [
    "CONTACT_MODELS",
    "MATTRESS_FLAT_RADIUS",
    "MATTRESS_FORCE",
    "MATTRESS_HEIGHT",
    "OBJECT_MATERIAL",
    "check_contact_model",
    "contact_parameters",
    "declares_contacts",
    "mattress_patch_radius",
]

#: ``label.contact`` values.
CONTACT_MODELS: tuple[str, ...] = ("hard", "soft", "auto")
#: Material of the objects (GraspIt!'s default body material).
OBJECT_MATERIAL = "wood"
#: GraspIt!'s mattress model: the normal force it assumes without dynamics (N) ...
MATTRESS_FORCE = 5.0
#: ... the mattress height (m) ...
MATTRESS_HEIGHT = 0.003
#: ... and the relative radius of curvature it uses for flat contacts (m).
MATTRESS_FLAT_RADIUS = 0.020


def check_contact_model(model) -> str:
    """``model`` if it names a contact model, else :class:`~nearcontact.errors.GraspError`."""
    if model not in CONTACT_MODELS:
        raise GraspError(f"contact must be one of {CONTACT_MODELS}, got {model!r}")
    return str(model)


def mattress_patch_radius(
    youngs: float,
    relative_radius: float = MATTRESS_FLAT_RADIUS,
    *,
    force: float = MATTRESS_FORCE,
    height: float = MATTRESS_HEIGHT,
) -> float:
    """Contact patch radius (m) of GraspIt!'s mattress model for a circular contact.

    ``delta = sqrt(force * height / (youngs * pi * R))`` (m) and ``a = sqrt(2 delta R)``
    with ``R`` the relative radius of curvature (m), ``youngs`` in Pa; 1.5 MPa and 20 mm
    give 4.0 mm.
    """
    if not (youngs > 0 and relative_radius > 0 and force > 0 and height > 0):
        raise GraspError("mattress_patch_radius: every argument must be > 0")
    delta = math.sqrt(force * height / (youngs * math.pi * relative_radius))
    return math.sqrt(2.0 * delta * relative_radius)


def declares_contacts(hand) -> bool:
    """True if some link of ``hand`` declares a material or a Young's modulus (``'auto'``
    then differs from ``'hard'``)."""
    return any(lk.material is not None or lk.youngs is not None for lk in hand.links)


def _link_table(hand, mu: float, object_material: str):
    """Per link ``(mu, soft, torsional_mu)`` arrays of the ``'auto'`` model."""
    n = len(hand.links)
    mus, soft, tmu = np.full(n, float(mu)), np.zeros(n, bool), np.zeros(n)
    for i, lk in enumerate(hand.links):
        if lk.material is not None:
            if lk.material not in MATERIALS:
                raise GraspError(
                    f"hand {hand.name!r}, link {lk.name!r}: unknown material {lk.material!r} "
                    f"(known: {', '.join(MATERIALS)})"
                )
            mus[i] = friction_coefficient(lk.material, object_material)
        if lk.youngs is not None:
            soft[i] = True
            tmu[i] = mus[i] * 8.0 * mattress_patch_radius(float(lk.youngs)) / 15.0
    return mus, soft, tmu


def contact_parameters(
    hand, contacts, *, model: str = "hard", mu: float, object_material: str = OBJECT_MATERIAL
) -> dict:
    """Keywords ``mu``, ``soft``, ``torsional_mu`` of :func:`~nearcontact.grasp.quality.epsilon`
    for the contacts of one grasp under a contact model (module docstring).

    Parameters
    ----------
    hand : HandModel
        The hand that made the contacts (its links' declarations; only for ``'auto'``).
    contacts : Contacts
        ``link`` (n,) indexes ``hand.links``.
    model : 'hard', 'soft' or 'auto'
    mu : float >= 0
        Friction of undeclared links (and of every contact for ``'hard'`` / ``'soft'``).
    object_material : str
        GraspIt! material of the object (default wood).

    Returns
    -------
    dict
        Scalars for ``'hard'``, ``'soft'`` and for ``'auto'`` on a hand that declares
        nothing (the scalar code path of ``epsilon``); ``(n,)`` arrays otherwise.
    """
    model = check_contact_model(model)
    if model == "hard" or (model == "auto" and not declares_contacts(hand)):
        return {"mu": mu}
    if model == "soft":
        return {"mu": mu, "soft": True}
    mus, soft, tmu = _link_table(hand, mu, object_material)
    link = np.asarray(contacts.link, dtype=np.int64)
    return {"mu": mus[link], "soft": soft[link], "torsional_mu": tmu[link]}
