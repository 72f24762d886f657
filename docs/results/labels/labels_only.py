"""The labels `nearcontact generate` would write (eps, eps_reason per variation; the family
mean), without the features: same nominal grasps, noise model, rng streams, closing and
epsilon as data.generate (run_task / grasp_samples). `--fraction f` closes a seeded random
fraction of each grasp's variations (all variations are still drawn, in order, so the kept
rows are exactly rows of the full set).

usage: python labels_only.py CONFIG [--fraction F] [--workers N] [--out JSON]
"""
import argparse, collections, json, time
from concurrent.futures import ProcessPoolExecutor
import numpy as np
from nearcontact.data import generate as G
from nearcontact.data.config import load_config
from nearcontact.data.loaders import load_hand_for, load_object_for

def grasp_variations(cfg, hand, obj, hcfg, ocfg, oi, frac):
    """Per nominal grasp ``g`` of one hand x object: ``(g, T (n, 4, 4), q (n, n_dof))``, a
    seeded ``frac`` of its variations (all are drawn, as `nearcontact generate` draws
    them, so the kept rows are rows of the full set)."""
    nom = G._nominal(cfg, hand, obj, hcfg, ocfg)
    noise = G.noise_model(hand, cfg, hcfg)
    for g in range(len(nom.q0)):
        rng = G.seeded_rng(cfg["seed"], f"grasp/{hcfg['name']}/{ocfg['name']}/{g}")
        Ts, qs = [], []
        for a, b, T, q in G.variation_batches(noise, nom.T_object_hand[g], nom.q0[g], rng, hand.dof_limits, 10**6):
            Ts.append(T); qs.append(q)
        T = np.concatenate(Ts); q = np.concatenate(qs)
        if frac < 1:
            keep = np.sort(np.random.default_rng(12345 + oi).choice(len(T), int(round(frac * len(T))), replace=False))
            T, q = T[keep], q[keep]
        yield g, T, q


def one(args):
    cfg, hi, oi, frac = args
    hcfg, ocfg = cfg["hands"][hi], cfg["objects"][oi]
    hand = load_hand_for(hcfg); obj = load_object_for(ocfg, hand.span)
    eps_all, rs_all = [], []
    for g, T, q in grasp_variations(cfg, hand, obj, hcfg, ocfg, oi, frac):
        for s in range(0, len(T), 256):
            res = G._close(hand, obj, T[s:s+256], q[s:s+256], trajectory=False)
            e, r = G._epsilon_values(res.contacts, obj, cfg["label"], hand)
            eps_all.append(e); rs_all += r
    return hcfg["name"], ocfg["name"], np.concatenate(eps_all).tolist(), rs_all

if __name__ == "__main__":
    ap = argparse.ArgumentParser(); ap.add_argument("config"); ap.add_argument("--fraction", type=float, default=1.0)
    ap.add_argument("--workers", type=int, default=2); ap.add_argument("--out")
    a = ap.parse_args(); cfg = load_config(a.config); t0 = time.time()
    jobs = [(cfg, hi, oi, a.fraction) for hi in range(len(cfg["hands"])) for oi in range(len(cfg["objects"]))]
    with ProcessPoolExecutor(a.workers) as ex:
        out = list(ex.map(one, jobs))
    per = collections.defaultdict(lambda: ([], []))
    summary = {}
    for h, o, e, r in out:
        per[h][0].extend(e); per[h][1].extend(r)
        summary.setdefault(h, {"objects": {}})["objects"][o] = round(float(np.mean(e)), 4)
    for h, (e, r) in per.items():
        e = np.asarray(e); c = collections.Counter(r)
        summary[h].update(n=len(e), frac_zero=round(float(np.mean(e == 0)), 4),
            frac_force_closure=round(c.get("ok", 0) / len(e), 4), mean_eps=round(float(e.mean()), 5),
            reasons={k: round(v / len(e), 4) for k, v in c.most_common()})
    summary["seconds"] = round(time.time() - t0, 1); summary["fraction"] = a.fraction
    print(json.dumps(summary, indent=1))
    if a.out: json.dump(summary, open(a.out, "w"), indent=1)
