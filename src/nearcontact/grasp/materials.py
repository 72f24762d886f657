"""GraspIt!'s material friction table.

Source: the hard-coded defaults of GraspIt! (``World::setDefaults`` in
``src/world.cpp`` of graspit-simulator/graspit), used when the user has not
edited the table in GraspIt's settings dialog. Seven materials; the table is
symmetric. ``frictionless`` gives 0 with everything.

Static coefficients (``STATIC``), used by GraspIt's quality measures
(``Contact::updateCof`` -> ``sCof``):

============  =====  =====  =====  =======  =====  ======  =====
\\             glass  metal  plast  wood     rubb   stone   frict
============  =====  =====  =====  =======  =====  ======  =====
glass         0.2    0.2    0.2    0.3      1.0    0.3     0
metal                0.2    0.2    0.3      1.0    0.4     0
plastic                     0.3    0.4      1.0    0.4     0
wood                               **0.4**  1.0    0.6     0
rubber                                      2.0    1.5     0
stone                                              0.7     0
============  =====  =====  =====  =======  =====  ======  =====

Kinetic coefficients (``KINETIC``) are GraspIt's ``kcofTable`` (used by its
dynamics only): each static value minus 0.1 (glass/metal/plastic/wood-rubber 0.9,
rubber-rubber 1.9, stone-stone 0.6, stone-rubber 1.4, ...).

nearcontact uses **wood-on-wood, mu = 0.4** (:data:`DEFAULT_MU`) as the default
friction of :func:`nearcontact.grasp.quality.epsilon`, as the paper's GraspIt!
setup does (GraspIt's default material for both hand links and objects is wood).
"""

from __future__ import annotations

from ..errors import GraspError

__all__ = ["DEFAULT_MU", "KINETIC", "MATERIALS", "STATIC", "friction_coefficient"]

#: GraspIt's material names, in its table order.
MATERIALS: tuple[str, ...] = (
    "frictionless",
    "glass",
    "metal",
    "plastic",
    "wood",
    "rubber",
    "stone",
)


def _table(pairs: dict[tuple[str, str], float]) -> dict[tuple[str, str], float]:
    out: dict[tuple[str, str], float] = {}
    for a in MATERIALS:
        out[(a, "frictionless")] = out[("frictionless", a)] = 0.0
    for (a, b), v in pairs.items():
        out[(a, b)] = out[(b, a)] = float(v)
    missing = [(a, b) for a in MATERIALS for b in MATERIALS if (a, b) not in out]
    assert not missing, missing
    return out


#: Static friction coefficients, ``STATIC[(a, b)]`` (symmetric), GraspIt! defaults.
STATIC: dict[tuple[str, str], float] = _table(
    {
        ("glass", "glass"): 0.2,
        ("glass", "metal"): 0.2,
        ("glass", "plastic"): 0.2,
        ("glass", "wood"): 0.3,
        ("glass", "rubber"): 1.0,
        ("glass", "stone"): 0.3,
        ("metal", "metal"): 0.2,
        ("metal", "plastic"): 0.2,
        ("metal", "wood"): 0.3,
        ("metal", "rubber"): 1.0,
        ("metal", "stone"): 0.4,
        ("plastic", "plastic"): 0.3,
        ("plastic", "wood"): 0.4,
        ("plastic", "rubber"): 1.0,
        ("plastic", "stone"): 0.4,
        ("wood", "wood"): 0.4,
        ("wood", "rubber"): 1.0,
        ("wood", "stone"): 0.6,
        ("rubber", "rubber"): 2.0,
        ("rubber", "stone"): 1.5,
        ("stone", "stone"): 0.7,
    }
)

#: Kinetic friction coefficients, ``KINETIC[(a, b)]`` (symmetric), GraspIt! defaults.
KINETIC: dict[tuple[str, str], float] = _table(
    {
        ("glass", "glass"): 0.1,
        ("glass", "metal"): 0.1,
        ("glass", "plastic"): 0.1,
        ("glass", "wood"): 0.2,
        ("glass", "rubber"): 0.9,
        ("glass", "stone"): 0.2,
        ("metal", "metal"): 0.1,
        ("metal", "plastic"): 0.1,
        ("metal", "wood"): 0.2,
        ("metal", "rubber"): 0.9,
        ("metal", "stone"): 0.3,
        ("plastic", "plastic"): 0.2,
        ("plastic", "wood"): 0.3,
        ("plastic", "rubber"): 0.9,
        ("plastic", "stone"): 0.3,
        ("wood", "wood"): 0.3,
        ("wood", "rubber"): 0.9,
        ("wood", "stone"): 0.5,
        ("rubber", "rubber"): 1.9,
        ("rubber", "stone"): 1.4,
        ("stone", "stone"): 0.6,
    }
)

#: Default friction coefficient: GraspIt's wood-on-wood static value.
DEFAULT_MU: float = STATIC[("wood", "wood")]


def friction_coefficient(a: str = "wood", b: str = "wood", *, kind: str = "static") -> float:
    """Friction coefficient between materials ``a`` and ``b`` from GraspIt's table.

    Names are case-insensitive (see :data:`MATERIALS`); ``kind`` is ``"static"``
    (default, what GraspIt's quality measures use) or ``"kinetic"``.

    >>> friction_coefficient("wood", "rubber")
    1.0
    """
    table = {"static": STATIC, "kinetic": KINETIC}.get(str(kind).lower())
    if table is None:
        raise GraspError(f"kind must be 'static' or 'kinetic', got {kind!r}")
    key = (str(a).lower(), str(b).lower())
    for name in key:
        if name not in MATERIALS:
            raise GraspError(
                f"unknown material {name!r}; GraspIt's materials are {list(MATERIALS)}"
            )
    return table[key]
