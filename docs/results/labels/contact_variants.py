"""Which part of GraspIt!'s PR2 contact model moves the labels (issue 12): the same closings
scored hard (base), all soft at mu 0.4 (soft_all), soft pads at 0.4 (softpads_0.4), hard pads
at rubber friction 1.0 (hard_pads1.0) and auto (soft rubber pads, plastic bars).
usage: python contact_variants.py CONFIG FRACTION OUT.npz   (CONFIG: hands [pr2])"""
import sys, time
import numpy as np
from nearcontact.data import generate as G
from nearcontact.data.config import load_config
from nearcontact.data.loaders import load_hand_for, load_object_for
from labels_only import grasp_variations  # this folder (the script's own path)
from nearcontact.grasp.quality import epsilon, epsilon_batch, graspit_torque_scale
from nearcontact.grasp.contact_model import mattress_patch_radius

cfg = load_config(sys.argv[1]); frac = float(sys.argv[2]); out = sys.argv[3]
hcfg = cfg["hands"][0]; hand = load_hand_for(hcfg)
PADS = [i for i, lk in enumerate(hand.links) if lk.youngs is not None]
a4 = mattress_patch_radius(1.5e6)
CUSTOM = {  # name: (mu_pad, soft_pad): pads only; other links hard 0.4
    "softpads_0.4": (0.4, True),
    "hard_pads1.0": (1.0, False),
}
names = ["base", "soft_all", "auto"] + list(CUSTOM)
rows = {k: [] for k in ["obj", "coll", "both", "ncontacts"] + names + [m + "_r" for m in names]}
t0 = time.time()
for oi, ocfg in enumerate(cfg["objects"]):
    obj = load_object_for(ocfg, hand.span)
    ts = graspit_torque_scale(obj.mesh, obj.center_of_mass)
    kw = dict(center=obj.center_of_mass, torque_scale=ts)
    for g, T, q in grasp_variations(cfg, hand, obj, hcfg, ocfg, oi, frac):
        tc = time.time()
        res = G._close(hand, obj, T, q, trajectory=False)
        tc = time.time() - tc; te = time.time()
        lab_hard = {k: v for k, v in cfg["label"].items() if k != "contact"}  # the label before
        e, r = G._epsilon_values(res.contacts, obj, lab_hard, hand)
        rows["base"] += e.tolist(); rows["base_r"] += r
        for name, c in (("soft_all", "soft"), ("auto", "auto")):
            rr = epsilon_batch(list(res.contacts), contact=c, hand=hand, mu=0.4, **kw)
            rows[name] += [x.value for x in rr]; rows[name + "_r"] += [x.reason for x in rr]
        for b, c in enumerate(res.contacts):
            rows["obj"].append(ocfg["name"]); rows["coll"].append(bool(res.initial_collision[b]))
            L = set(np.asarray(c.link).tolist())
            rows["both"].append(bool(L & {1, 2}) and bool(L & {3, 4})); rows["ncontacts"].append(len(c.points))
            for m, (mup, soft) in CUSTOM.items():
                if len(c.points) == 0:
                    rows[m].append(0.0); rows[m + "_r"].append("too_few_contacts"); continue
                pad = np.isin(c.link, PADS); mu = np.where(pad, mup, 0.4)
                x = epsilon(c.points, c.normals, mu=mu, soft=pad & soft, torsional_mu=mu * 8 * a4 / 15, **kw)
                rows[m].append(x.value); rows[m + "_r"].append(x.reason)
    print(ocfg["name"], len(T), "close %.1fs eps %.1fs total %ds" % (tc, time.time() - te, time.time() - t0), flush=True)
np.savez(out, **{k: np.asarray(v) for k, v in rows.items()})
