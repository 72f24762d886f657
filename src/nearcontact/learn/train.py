"""Training, fine-tuning and prediction for the paper's CNNs and the MLP baseline.

The training set of a fold is read once into memory as float32 tensors (the
paper-sized SDF sets are a few hundred MB) and shuffled with a seeded
``torch.Generator``; Adam, MSE on the normalised (mu_eps, sigma^2_eps) for
regression, ``BCEWithLogitsLoss`` for classification (IV-A.4, IV-B.4).

Determinism: model initialisation and shuffling are seeded from ``config.seed``
inside :func:`torch.random.fork_rng` (the caller's global RNG is left untouched),
``torch.use_deterministic_algorithms(True)`` is switched on for the run and the
thread count is fixed (``config.num_threads``); on CPU two runs with the same seed
and thread count give bit-identical weights. The previous settings are restored.

Fine-tuning (IV-B.4): :func:`finetune` copies a trained model, freezes its conv
layers and retrains the dense layers on a target set; when the task changes (a
regression model pre-trained on simulated epsilon, fine-tuned to classify success)
the output layer is replaced by a freshly initialised one.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError, InputShapeError, require_extra
from .datasets import (
    FEATURE_SCALE,
    FEATURES,
    LABEL_OFFSETS,
    SUCCESS_THRESHOLD,
    FeatureNorm,
    LabelTransform,
    check_indices,
    load_features,
    load_pose_inputs,
    regression_labels,
    success_labels,
    table_len,
)
from .models import TASKS

MODELS = ("cnn", "mlp")


@dataclass
class TrainConfig:
    """Training hyper-parameters (paper defaults: 150 epochs, batch 32, lr 1e-3).

    feature : "sdf" | "wedge" (input of the CNN; ignored by ``model="mlp"``)
    task : "regression" (mu_eps, sigma^2_eps) | "classification" (success logit)
    model : "cnn" (:class:`GraspCNN`) | "mlp" (:class:`JointPoseMLP` baseline)
    num_threads : torch CPU threads for the run (``None``: leave torch's setting)
    orientation : append the ``<feature>_orientation`` channels
    feature_scale : metres, fixed input scale (:class:`FeatureNorm`)
    success_threshold : epsilon threshold for the success label without ``success``
    label_offsets : offsets ``c`` of the log label transform
    """

    epochs: int = 150
    batch_size: int = 32
    lr: float = 1e-3
    seed: int = 0
    feature: str = "sdf"
    task: str = "regression"
    model: str = "cnn"
    device: str = "cpu"
    weight_decay: float = 0.0
    num_threads: int | None = None
    conv_channels: tuple = (32, 64, 64)
    hidden: int = 128
    mlp_hidden: tuple = (128, 128)
    orientation: bool = False
    feature_scale: float = FEATURE_SCALE
    success_threshold: float = SUCCESS_THRESHOLD
    label_offsets: tuple = LABEL_OFFSETS
    deterministic: bool = True

    def __post_init__(self):
        self.conv_channels = tuple(int(c) for c in self.conv_channels)
        self.mlp_hidden = tuple(int(c) for c in self.mlp_hidden)
        self.label_offsets = tuple(float(c) for c in self.label_offsets)
        self.validate()

    def validate(self) -> None:
        def bad(name, why):
            raise ConfigError(f"TrainConfig.{name} {why}, got {getattr(self, name)!r}")

        if self.feature not in FEATURES:
            bad("feature", f"must be one of {FEATURES}")
        if self.task not in TASKS:
            bad("task", f"must be one of {TASKS}")
        if self.model not in MODELS:
            bad("model", f"must be one of {MODELS}")
        for name in ("epochs", "batch_size"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < (0 if name == "epochs" else 1):
                bad(name, "must be a positive integer")
        if not self.lr > 0:
            bad("lr", "must be > 0")
        if self.weight_decay < 0:
            bad("weight_decay", "must be >= 0")
        if self.num_threads is not None and self.num_threads < 1:
            bad("num_threads", "must be >= 1 or None")
        if len(self.conv_channels) != 3 or min(self.conv_channels) < 1:
            bad("conv_channels", "must be three positive ints")
        if len(self.label_offsets) != 2 or min(self.label_offsets) <= 0:
            bad("label_offsets", "must be two positive floats")
        if not self.feature_scale > 0:
            bad("feature_scale", "must be > 0")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        for k in ("conv_channels", "mlp_hidden", "label_offsets"):
            d[k] = list(d[k])
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f"unknown TrainConfig field(s) {unknown}")
        return cls(**d)

    def replace(self, **changes) -> TrainConfig:
        return dataclasses.replace(self, **changes)

    def feature_norm(self) -> FeatureNorm:
        return FeatureNorm(self.feature, self.feature_scale, orientation=self.orientation)


@dataclass
class TrainResult:
    """A trained model with what is needed to use it.

    model : torch ``nn.Module`` (on ``config.device``)
    history : ``{"loss": [epochs], "val_loss": [epochs] or [], "initial_loss": float,
        "epoch_seconds": [epochs], "finetuned": bool}`` (losses in normalised units)
    label_transform : :class:`LabelTransform` (identity for classification)
    feature_norm : :class:`FeatureNorm`
    n_train : training samples; train_seconds : wall time of the epochs;
    samples_per_s : ``n_train * epochs / train_seconds``
    """

    model: object
    history: dict
    label_transform: LabelTransform
    feature_norm: FeatureNorm
    config: TrainConfig
    n_train: int = 0
    train_seconds: float = 0.0
    samples_per_s: float = 0.0
    extra: dict = field(default_factory=dict)

    def predict(self, table, indices=None, batch_size: int = 1024) -> dict:
        """Predictions for rows ``indices`` of ``table`` (all rows by default), see
        :func:`predict_arrays`."""
        if indices is None:
            indices = np.arange(table_len(table))
        X = prepare_inputs(table, indices, self.config, self.feature_norm)
        return predict_arrays(self.model, X, self.label_transform, self.config.task, batch_size)


# ----------------------------------------------------------------- helpers


def prepare_inputs(table, indices, config: TrainConfig, norm: FeatureNorm | None = None):
    """Model inputs for rows ``indices``: ``(n, C, H, W)`` (cnn) or ``(n, n_dof+9)`` (mlp)."""
    if config.model == "mlp":
        return load_pose_inputs(table, indices)
    return load_features(table, indices, norm or config.feature_norm())


def prepare_targets(table, indices, config: TrainConfig, transform: LabelTransform | None = None):
    """``(targets (n, k) float32, transform)``; the transform is fitted when not given."""
    if config.task == "regression":
        y = regression_labels(table, indices)
        if transform is None:
            transform = LabelTransform.fit(y, config.label_offsets)
        return transform.forward(y).astype(np.float32), transform
    y = success_labels(table, indices, config.success_threshold).astype(np.float32)[:, None]
    return y, LabelTransform.identity()


@contextlib.contextmanager
def torch_session(config: TrainConfig):
    """Seeded, deterministic torch settings for one run; restores the previous ones."""
    torch = require_extra("torch", "torch")
    prev_threads = torch.get_num_threads()
    prev_det = torch.are_deterministic_algorithms_enabled()
    prev_warn = torch.is_deterministic_algorithms_warn_only_enabled()
    try:
        if config.num_threads is not None:
            torch.set_num_threads(int(config.num_threads))
        if config.deterministic:
            torch.use_deterministic_algorithms(True, warn_only=config.device != "cpu")
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(config.seed))
            yield torch
    finally:
        torch.set_num_threads(prev_threads)
        torch.use_deterministic_algorithms(prev_det, warn_only=prev_warn)


def new_model(config: TrainConfig, input_shape):
    """An untrained model for ``config`` and inputs of per-sample shape ``input_shape``."""
    from .models import build_model

    if config.model == "mlp":
        spec = {
            "kind": "JointPoseMLP",
            "n_inputs": int(input_shape[0]),
            "task": config.task,
            "hidden": list(config.mlp_hidden),
        }
    else:
        C, H, W = input_shape
        spec = {
            "kind": "GraspCNN",
            "in_channels": int(C),
            "input_hw": [int(H), int(W)],
            "task": config.task,
            "conv_channels": list(config.conv_channels),
            "hidden": int(config.hidden),
        }
    return build_model(spec)


def _loss_fn(torch, task):
    return torch.nn.MSELoss() if task == "regression" else torch.nn.BCEWithLogitsLoss()


def _eval_loss(torch, model, X, Y, loss_fn, batch_size=2048) -> float:
    model.eval()
    total = 0.0
    with torch.no_grad():
        for s in range(0, len(X), batch_size):
            xb, yb = X[s : s + batch_size], Y[s : s + batch_size]
            total += float(loss_fn(model(xb), yb)) * len(xb)
    return total / max(len(X), 1)


def _fit(torch, model, params, X, Y, config, progress, val=None, desc="train"):
    """The training loop; returns ``(history, seconds)``."""
    dev = torch.device(config.device)
    model.to(dev)
    Xt = torch.from_numpy(np.ascontiguousarray(X)).to(dev)
    Yt = torch.from_numpy(np.ascontiguousarray(Y)).to(dev)
    if val is not None:
        Xv = torch.from_numpy(np.ascontiguousarray(val[0])).to(dev)
        Yv = torch.from_numpy(np.ascontiguousarray(val[1])).to(dev)
    loss_fn = _loss_fn(torch, config.task)
    opt = torch.optim.Adam(params, lr=config.lr, weight_decay=config.weight_decay)
    gen = torch.Generator().manual_seed(int(config.seed))
    n, bs = len(Xt), int(config.batch_size)
    history = {
        "loss": [],
        "val_loss": [],
        "epoch_seconds": [],
        "initial_loss": _eval_loss(torch, model, Xt, Yt, loss_fn),
    }
    from tqdm import tqdm

    bar = tqdm(
        range(config.epochs),
        desc=desc,
        unit="epoch",
        disable=not progress or not sys.stderr.isatty(),
        leave=False,
    )
    t_start = time.perf_counter()
    for _ in bar:
        t0 = time.perf_counter()
        model.train()
        perm = torch.randperm(n, generator=gen).to(dev)
        total = 0.0
        for s in range(0, n, bs):
            b = perm[s : s + bs]
            xb, yb = Xt[b], Yt[b]
            opt.zero_grad(set_to_none=True)
            loss = loss_fn(model(xb), yb)
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(b)
        history["loss"].append(total / n)
        history["epoch_seconds"].append(time.perf_counter() - t0)
        post = {"loss": f"{total / n:.4g}"}
        if val is not None:
            history["val_loss"].append(_eval_loss(torch, model, Xv, Yv, loss_fn))
            post["val"] = f"{history['val_loss'][-1]:.4g}"
        bar.set_postfix(post)
    seconds = time.perf_counter() - t_start
    model.eval()
    return history, seconds


def _result(model, history, transform, norm, config, n_train, seconds, extra=None):
    """The :class:`TrainResult` of a training or fine-tuning run."""
    kw = {} if extra is None else {"extra": extra}
    return TrainResult(
        model=model,
        history=history,
        label_transform=transform,
        feature_norm=norm,
        config=config,
        n_train=n_train,
        train_seconds=seconds,
        samples_per_s=n_train * config.epochs / seconds if seconds > 0 else 0.0,
        **kw,
    )


# ------------------------------------------------------------------- public


def train_model(
    table,
    indices=None,
    config: TrainConfig | None = None,
    progress: bool = True,
    val_indices=None,
) -> TrainResult:
    """Train a model on rows ``indices`` of a sample table.

    Parameters
    ----------
    table : sample table (see :mod:`nearcontact.learn.datasets`)
    indices : (n,) int, training rows (default: all)
    config : :class:`TrainConfig` (default: paper defaults)
    progress : show a tqdm bar (only when stderr is a terminal)
    val_indices : optional rows whose loss is recorded per epoch (training curves)
    """
    config = config or TrainConfig()
    n_all = table_len(table)
    idx = np.arange(n_all) if indices is None else check_indices(indices, n_all)
    norm = config.feature_norm()
    X = prepare_inputs(table, idx, config, norm)
    Y, transform = prepare_targets(table, idx, config)
    val = None
    if val_indices is not None:
        vidx = check_indices(val_indices, n_all, "val_indices")
        val = (
            prepare_inputs(table, vidx, config, norm),
            prepare_targets(table, vidx, config, transform)[0],
        )
    with torch_session(config) as torch:
        model = new_model(config, X.shape[1:])
        if config.model == "mlp":
            model.set_input_stats(X)
        history, seconds = _fit(torch, model, model.parameters(), X, Y, config, progress, val)
    history["finetuned"] = False
    return _result(model, history, transform, norm, config, len(idx), seconds)


def finetune(
    model,
    table,
    indices=None,
    config: TrainConfig | None = None,
    freeze_conv: bool = True,
    progress: bool = True,
    feature_norm: FeatureNorm | None = None,
    val_indices=None,
) -> TrainResult:
    """Fine-tune a copy of a trained ``model`` on rows ``indices`` (IV-B.4).

    ``model`` is a torch module (or a :class:`TrainResult` / loaded checkpoint with a
    ``.model``); it is not modified. With ``freeze_conv`` the conv layers keep their
    weights and only the dense layers are trained. When ``config.task`` differs from
    the model's task the output layer is re-initialised (seeded by ``config.seed``).
    ``feature_norm`` defaults to the pre-trained one when ``model`` carries it, so the
    inputs are scaled as during pre-training. Raises :class:`ConfigError` when the
    target inputs do not fit the model.
    """
    config = config or TrainConfig()
    if feature_norm is None and getattr(model, "feature_norm", None) is not None:
        feature_norm = model.feature_norm
    base = getattr(model, "model", model)
    spec = getattr(base, "spec", None)
    if spec is None:
        raise ConfigError("finetune needs a GraspCNN / JointPoseMLP (no .spec found)")
    if (spec["kind"] == "GraspCNN") != (config.model == "cnn"):
        raise ConfigError(f"config.model={config.model!r} does not match a {spec['kind']}")
    norm = feature_norm or config.feature_norm()
    if config.model == "cnn" and norm.feature != config.feature:
        raise ConfigError(
            f"the pre-trained model takes {norm.feature!r} features, config.feature is "
            f"{config.feature!r}"
        )
    n_all = table_len(table)
    idx = np.arange(n_all) if indices is None else check_indices(indices, n_all)
    X = prepare_inputs(table, idx, config, norm)
    if spec["kind"] == "GraspCNN":
        want = (spec["in_channels"], *spec["input_hw"])
        if tuple(X.shape[1:]) != tuple(want):
            raise ConfigError(
                f"target inputs have shape {tuple(X.shape[1:])} per sample, the pre-trained "
                f"model expects {tuple(want)}"
            )
    elif X.shape[1] != spec["n_inputs"]:
        raise ConfigError(
            f"target inputs have {X.shape[1]} values, model expects {spec['n_inputs']}"
        )
    Y, transform = prepare_targets(table, idx, config)
    val = None
    if val_indices is not None:
        vidx = check_indices(val_indices, n_all, "val_indices")
        val = (
            prepare_inputs(table, vidx, config, norm),
            prepare_targets(table, vidx, config, transform)[0],
        )
    with torch_session(config) as torch:
        m = copy.deepcopy(base).cpu()
        if m.task != config.task:
            m.reset_head(config.task)
        for p in m.conv.parameters():
            p.requires_grad_(not freeze_conv)
        params = [p for p in m.parameters() if p.requires_grad]
        if not params:
            raise ConfigError("nothing to train: every parameter is frozen")
        history, seconds = _fit(torch, m, params, X, Y, config, progress, val, desc="finetune")
        for p in m.parameters():
            p.requires_grad_(True)
    history["finetuned"] = True
    extra = {"freeze_conv": bool(freeze_conv), "pretrained_spec": dict(spec)}
    return _result(m, history, transform, norm, config, len(idx), seconds, extra)


def predict_arrays(model, X, label_transform: LabelTransform, task: str, batch_size: int = 1024):
    """Run ``model`` on prepared inputs ``X`` and return predictions in original units.

    Regression: ``{"eps_mean": (n,), "eps_var": (n,)}`` float64.
    Classification: ``{"logit": (n,), "p_success": (n,)}`` float64.
    """
    torch = require_extra("torch", "torch")
    X = np.ascontiguousarray(X, dtype=np.float32)
    if task not in TASKS:
        raise ConfigError(f"task must be one of {TASKS}, got {task!r}")
    try:
        dev = next(model.parameters()).device
    except StopIteration:  # pragma: no cover
        dev = torch.device("cpu")
    model.eval()
    outs = []
    with torch.no_grad():
        for s in range(0, len(X), batch_size):
            xb = torch.from_numpy(X[s : s + batch_size]).to(dev)
            try:
                outs.append(model(xb).double().cpu().numpy())
            except RuntimeError as exc:
                raise InputShapeError(
                    f"inputs of shape {X.shape} do not fit the model: {exc}"
                ) from exc
    out = np.concatenate(outs, 0) if outs else np.zeros((0, 2 if task == "regression" else 1))
    if task == "regression":
        y = label_transform.inverse(out)
        return {"eps_mean": y[:, 0], "eps_var": y[:, 1]}
    logit = out[:, 0]
    return {"logit": logit, "p_success": 1.0 / (1.0 + np.exp(-logit))}
