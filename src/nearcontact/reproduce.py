"""``nearcontact reproduce``: generate -> train -> evaluate, and a report directory.

The main job of the package. For a preset (``quick``, ``paper``, or ``tiny`` for
tests) it

1. generates the simulated epsilon dataset of the preset (all its hands; resumable:
   rerunning with the same ``--out`` reuses complete shards),
2. runs k-fold CV (k = 3) of the SDF and wedge CNNs and of the constant-mean and
   joint+pose MLP baselines per hand, and writes the **Table II** analogue,
3. for the Barrett hand (the paper's real-world experiment), builds the **Table I**
   analogue on a *separate* target set (the same objects, grasps drawn with another
   seed, so nothing of it was seen in pre-training): the ``eps > 0.002`` baseline,
   GQ Model 1 (learned mu_eps thresholded), GQ Model 2 (classifier on the target set),
   GQ Model 3 (with pose-noise augmentation, features recomputed) and GQ Model 4
   (pre-trained on the simulated set's regression task, conv layers frozen, dense
   layers fine-tuned). The target set's success label is ``eps_mean > 0.002`` by
   default; with ``physics=True`` (``--physics``) it is the MuJoCo shake test of each
   grasp (the target set is generated with ``physics: {enabled: true}``, the paper's
   15 s shake, and its ``success`` column is the label); the report says which,
4. writes ``report.md`` (provenance, both tables, timings), the tables as Markdown +
   JSON and the plots, and prints the Table II analogue.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

#: training epochs per preset (the paper trains 150)
PRESET_EPOCHS = {"tiny": 3, "quick": 15, "paper": 150}
#: epochs of the Table I models (the quick preset halves them to stay within ~10 minutes)
PRESET_TABLE1_EPOCHS = {"tiny": 2, "quick": 7, "paper": 150}
#: nominal grasps per object of the Table I target set (default: the preset's own)
PRESET_TARGET_GRASPS = {"quick": 2}
#: the physics Table I target set per preset: (objects of the paper set, grasps per object);
#: presets not listed use every paper object and the whole set (84 grasps per object)
PRESET_PHYSICS_TARGET = {"quick": (("box-m", "cylinder-m", "cone-m", "ellipsoid-m"), 42)}
#: augmentation copies per target grasp for GQ Model 3 (paper: 572 -> 7,056, about 12)
PRESET_AUGMENT = {"tiny": 2, "quick": 2, "paper": 12}


class FeatureRecomputer:
    """``feature_fn(hand_name, object_name, T_object_hand (M,4,4), q (M,n_dof)) -> dict``.

    Recomputes the dataset's feature fields (same hands, grids, objects and settings as
    the dataset config ``cfg``) for new poses; hands and prepared objects are cached by
    the generator's loaders.
    """

    def __init__(self, cfg: dict):
        self.cfg = cfg

    def __call__(self, hand_name, object_name, T_object_hand, q):
        from .data.generate import _features, _load_hand, _load_object

        hand = _load_hand(next(h for h in self.cfg["hands"] if h["name"] == hand_name))
        obj = _load_object(
            next(o for o in self.cfg["objects"] if o["name"] == object_name), hand.span
        )
        feats = dict(self.cfg["features"], temporal=False)
        return _features(hand, obj, np.asarray(T_object_hand), np.asarray(q), None, feats)


def target_config(cfg: dict, hand: str = "barrett", *, physics: bool = False) -> dict | None:
    """The Table I target set: the preset restricted to ``hand``.

    ``physics=False``: the preset's objects, nominal grasps drawn with another seed
    (``eps_mean > 0.002`` labels). ``physics=True``: the paper's real-world protocol --
    the IV-B.2 grasp set (``grasps.source: paper_set``; 12 translations x 7
    orientations of the open hand per object) on the paper's objects, each grasp one
    sample (no noise variations: one variation with zero pose noise), labelled by the
    shake test (``physics.enabled``, keeping the preset's physics settings if it has
    them, else the defaults of :data:`nearcontact.data.config.PHYSICS_SCHEMA`);
    :data:`PRESET_PHYSICS_TARGET` cuts it for the small presets. The result is
    re-validated. ``None`` when the preset has no such hand.
    """
    hands = [h for h in cfg["hands"] if h["name"] == hand]
    if not hands:
        return None
    out = json.loads(json.dumps(cfg))
    out["hands"] = hands
    out["seed"] = int(cfg["seed"]) + 1_000_003
    out["name"] = f"{cfg.get('name', 'dataset')}-target-{hand}"
    if not physics:
        if cfg.get("name") in PRESET_TARGET_GRASPS:
            out["grasps"]["per_object"] = PRESET_TARGET_GRASPS[cfg["name"]]
        return out
    from .data.config import validate_config
    from .grasp.paper_grasps import PAPER_OBJECTS, paper_set_size

    objects, per_object = PRESET_PHYSICS_TARGET.get(
        cfg.get("name"), (PAPER_OBJECTS, paper_set_size())
    )
    out["objects"] = [{"name": o} for o in objects]
    out["grasps"] = dict(out["grasps"], source="paper_set", per_object=int(per_object))
    out["noise"] = {
        "n_translations": 1,
        "n_orientations": 1,
        "n_joint": 0,
        "sigma_rpy": 0.0,
        "translation_sigma_fraction": 0.0,
        "joint_noise": False,
    }
    for h in out["hands"]:
        h.pop("noise", None)
    out["shard"] = dict(out["shard"], grasps=min(int(per_object), 12))
    out["physics"] = dict(out.get("physics") or {}, enabled=True)
    return validate_config(out)


def reproduce(
    preset: str = "quick",
    out_dir="nearcontact-report",
    *,
    executor: str = "serial",
    workers: int | None = None,
    epochs: int | None = None,
    k: int = 3,
    table1: bool = True,
    physics: bool = False,
    progress: bool = True,
) -> dict:
    """Run the whole pipeline; return the summary dict (also written as JSON).

    ``physics=True`` labels the Table I target set by the MuJoCo shake test instead of
    ``eps_mean > 0.002`` (needs ``mujoco``).
    """
    from .data.config import load_config
    from .data.generate import generate_dataset
    from .learn.evaluate import augment_table, evaluate_table
    from .learn.train import TrainConfig, train_model

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict = {}
    cfg = load_config(preset)
    name = str(cfg.get("name", preset))
    t1_epochs = int(epochs or PRESET_TABLE1_EPOCHS.get(name, 150))
    epochs = int(epochs or PRESET_EPOCHS.get(name, 150))
    config = TrainConfig(epochs=epochs, seed=int(cfg["seed"]))
    config1 = config.replace(epochs=t1_epochs)

    t0 = time.perf_counter()
    sim = generate_dataset(
        cfg, out / "dataset", executor=executor, workers=workers, progress=progress
    )
    timings["generate_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    summary = evaluate_table(
        sim, out / "table2", config, k=k, classification=False, progress=progress
    )
    timings["table2_s"] = time.perf_counter() - t0
    table2_md = (out / "table2" / "table2.md").read_text()

    table1_md = ""
    if table1:
        tcfg = target_config(cfg, physics=physics)
        if tcfg is not None:
            t0 = time.perf_counter()
            target = generate_dataset(
                tcfg, out / "target", executor=executor, workers=workers, progress=progress
            )
            timings["generate_target_s"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            sim_barrett = sim.hand("barrett")
            pretrained = {}
            for feat in ("sdf", "wedge"):
                if feat in sim_barrett:
                    n = len(sim_barrett)
                    pretrained[feat] = train_model(
                        sim_barrett,
                        np.arange(n),
                        config1.replace(feature=feat, task="regression"),
                        progress=progress,
                    )
            recompute = FeatureRecomputer(tcfg)
            rng = np.random.default_rng(int(cfg["seed"]) + 7)
            n_aug = PRESET_AUGMENT.get(name, 12)

            def augment(table, idx):
                return augment_table(table, n_aug, recompute, rng, indices=idx)

            t1 = evaluate_table(
                target,
                out / "table1",
                config1,
                k=k,
                baselines=False,
                classification=True,
                pretrained=pretrained,
                augment=augment,
                progress=progress,
            )
            summary["table1"] = t1.get("table1", {})
            timings["table1_s"] = time.perf_counter() - t0
            parts = sorted((out / "table1").glob("table1_*.md"))
            table1_md = "\n".join(p.read_text() for p in parts)

    summary["timings"] = timings
    summary["preset"] = name
    summary["epochs"] = epochs
    summary["table1_epochs"] = t1_epochs
    if physics:  # the default summary keeps its keys
        summary["table1_label"] = "shake_test"
    report = _report(
        name, cfg, sim, epochs, k, table2_md, table1_md, timings, t1_epochs, physics=physics
    )
    (out / "report.md").write_text(report)
    from .learn.evaluate import _jsonable

    (out / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2, sort_keys=True))
    return summary


#: the Table I success-label sentence of the report, by label source
LABEL_TEXT = {
    False: "expected epsilon above 0.002 (until the physics shake test provides labels)",
    True: "the MuJoCo shake test of each grasp (close, lift, shake; `success` column of "
    "the target set, physics settings {settings})",
}


def _report(
    name, cfg, sim, epochs, k, table2_md, table1_md, timings, t1_epochs, *, physics=False
) -> str:
    from . import __version__

    attrs = dict(getattr(sim, "attrs", {}) or {})
    lines = [
        f"# nearcontact reproduction report — preset `{name}`",
        "",
        f"nearcontact {__version__}; dataset config hash `{attrs.get('config_hash')}`, seed "
        f"{attrs.get('seed')}, git commit `{attrs.get('git_commit')}`; {len(sim)} samples; "
        f"{k}-fold CV, {epochs} epochs (paper: 150), Adam lr 1e-3, batch 32.",
        "",
        "Timings (s): " + ", ".join(f"{k_}: {v:.1f}" for k_, v in timings.items()),
        "",
        table2_md,
    ]
    if table1_md:
        if physics:
            settings = target_config(cfg, physics=True)["physics"]
            label = LABEL_TEXT[True].format(
                settings=", ".join(f"{k_}={v}" for k_, v in settings.items() if k_ != "enabled")
            )
        else:
            label = LABEL_TEXT[False]
        lines += [
            "",
            f"Table I analogue on a separate Barrett target set ({t1_epochs} epochs). "
            f"Success label: {label}; the "
            "eps > 0.002 baseline uses each grasp's own epsilon after closing.",
            "",
            table1_md,
        ]
    return "\n".join(lines) + "\n"


def add_parser(sub) -> None:
    p = sub.add_parser(
        "reproduce",
        help="generate -> train -> evaluate: the paper's Tables II and I in a report directory",
        description=__doc__.split("\n\n", 1)[0],
    )
    p.add_argument(
        "--preset", default="quick", help="quick (default), paper, tiny, or a config file"
    )
    p.add_argument("--out", default="nearcontact-report", help="report directory")
    p.add_argument("--executor", default="serial", choices=["serial", "process", "ray"])
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--epochs", type=int, default=None, help="override the preset's epochs")
    p.add_argument("--k", type=int, default=3, help="CV folds (default 3)")
    p.add_argument("--no-table1", action="store_true", help="skip the Table I analogue")
    p.add_argument(
        "--physics",
        action="store_true",
        help="label the Table I target set by the MuJoCo shake test (default: eps_mean > 0.002)",
    )
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_run)


def _run(args) -> int:
    t0 = time.perf_counter()
    reproduce(
        args.preset,
        args.out,
        executor=args.executor,
        workers=args.workers,
        epochs=args.epochs,
        k=args.k,
        table1=not args.no_table1,
        physics=args.physics,
        progress=not args.no_progress,
    )
    print((Path(args.out) / "table2" / "table2.md").read_text())
    print(f"report: {Path(args.out).resolve() / 'report.md'} ({time.perf_counter() - t0:.0f} s)")
    return 0
