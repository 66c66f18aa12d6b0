"""``neural``: a small learned sequence model from prosody to head motion (issue 24).

The question a reader asks first today: does the 2007 HMM hold up against a small learned model
on the same data? :class:`NeuralProsodyModel` is that model, sized for the workspace's corpora
(minutes of speech, 2 CPU cores), not a state-of-the-art gesture generator.

Model
-----
Input: f^p = [P, ΔP, I] (§2.2) brought to the gesture rate (``to_gesture_rate``), standardised
with the training mean and scale. Choice: f^p only, not the log-mel spectrum the issue allows as
an option — every HMM system of Table 1 sees only f^p, so the comparison is of models on the same
information, not of features. A stack of ``n_layers`` non-causal 1-D convolutions over time
(kernel ``kernel`` frames, dilations 1, 2, 4, …, GELU, edge-replicated padding), so each output
frame sees ``1 + (kernel − 1)(2^n_layers − 1)`` frames of speech around it (57 frames ≈ ±0.95 s at
the defaults, the ±0.5 s window of issue 11's variants and more). Output per frame: the mean and
the log-variance of a diagonal Gaussian over the standardised gesture features
f^g = [θ, Δθ] (eq. 1). Choice of a per-frame Gaussian over a mixture density network: the issue
allows either; the Gaussian's sample is turned into a trajectory by the paper's MLPG
(:mod:`analysis.synthesis.neural`), which makes each draw an exact sample of the trajectory model
— a head that moves, not the conditional mean — and its variance is itself a function of the
speech (the head may move *more* when the speech is louder), which a fixed residual covariance
(``prosody_regression``) cannot express.

Training
--------
Gaussian negative log-likelihood, Adam, mini-batches of random ``chunk``-frame windows of the
training recordings. **Early stopping** on a held-out part of the training split: the last
``held_out`` fraction (15 %) of every training recording, contiguous (frames are autocorrelated:
a random frame split would leak); the parameters of the best held-out epoch are kept, training
stops after ``patience`` epochs without improvement or at ``max_epochs``. Seeded and
deterministic on CPU: the seed comes from ``random_state`` (an int or a ``np.random.Generator``),
``torch.manual_seed`` and ``torch.use_deterministic_algorithms(True)`` are set, and torch runs
with ``n_threads`` threads (1 by default; the previous settings are restored afterwards), so the
same seed gives bit-identical parameters on the same machine.

Storage
-------
Plain data only (no pickle, no ``torch.save``): ``<base>.npz`` with every parameter array and the
standardisers, ``<base>.json`` with the architecture spec and the shapes; :meth:`load` checks the
class, version and every shape against the spec.

torch is imported inside the methods that need it: importing :mod:`analysis.models` (every
notebook, the CLI) must not pay torch's start-up (~1 s) when no neural model is used.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from analysis.core.errors import ModelError, ParameterError

__all__ = ["NEURAL_VERSION", "NEURAL_DEFAULTS", "NeuralProsodyModel", "train_neural"]

NEURAL_VERSION = 1
#: Defaults of :class:`NeuralProsodyModel` (notebook 05b and bench/ pass them explicitly).
NEURAL_DEFAULTS = dict(channels=32, kernel=9, n_layers=3, max_epochs=150, patience=12, lr=3e-3,
                       weight_decay=1e-4, chunk=256, batch=16, held_out=0.15, n_threads=1)
#: log-variance is clamped here (standardised units): a variance of e^−6 … e^3
_LOGVAR_RANGE = (-6.0, 3.0)
_N_IN, _N_OUT = 3, 6


def _param_shapes(channels: int, kernel: int, n_layers: int) -> dict:
    """Name → shape of every parameter of the network (the spec :meth:`load` checks)."""
    shapes = {}
    c_in = _N_IN
    for i in range(n_layers):
        shapes[f"conv{i}.weight"] = (channels, c_in, kernel)
        shapes[f"conv{i}.bias"] = (channels,)
        c_in = channels
    shapes["head.weight"] = (2 * _N_OUT, channels, 1)
    shapes["head.bias"] = (2 * _N_OUT,)
    return shapes


def _build(torch, channels: int, kernel: int, n_layers: int):
    """The network as a torch module; parameters named as in :func:`_param_shapes`."""
    nn = torch.nn

    class Net(nn.Module):
        def __init__(self):
            super().__init__()
            c_in = _N_IN
            for i in range(n_layers):
                setattr(self, f"conv{i}", nn.Conv1d(c_in, channels, kernel, dilation=2 ** i))
                c_in = channels
            self.head = nn.Conv1d(channels, 2 * _N_OUT, 1)
            self.pads = [(kernel - 1) * 2 ** i // 2 for i in range(n_layers)]

        def forward(self, x):                      # x: (B, 3, T)
            h = x
            for i, p in enumerate(self.pads):
                h = nn.functional.pad(h, (p, p), mode="replicate")
                h = nn.functional.gelu(getattr(self, f"conv{i}")(h))
            out = self.head(h)
            mu, logvar = out[:, :_N_OUT], out[:, _N_OUT:]
            return mu, torch.clamp(logvar, *_LOGVAR_RANGE)

    return Net()


class _TorchSettings:
    """Deterministic single-process torch for the duration of a fit or a prediction."""

    def __init__(self, torch, n_threads: int):
        self.torch, self.n = torch, int(n_threads)

    def __enter__(self):
        t = self.torch
        self.prev = (t.get_num_threads(), t.are_deterministic_algorithms_enabled())
        t.set_num_threads(self.n)
        t.use_deterministic_algorithms(True)
        return self

    def __exit__(self, *exc):
        self.torch.set_num_threads(self.prev[0])
        self.torch.use_deterministic_algorithms(self.prev[1])
        return False


def _seed(random_state) -> int:
    if isinstance(random_state, np.random.Generator):
        return int(random_state.integers(0, 2 ** 62))
    if isinstance(random_state, (int, np.integer)) and not isinstance(random_state, bool):
        return int(np.random.default_rng(int(random_state)).integers(0, 2 ** 62))
    raise ParameterError(f"random_state={random_state!r} must be an int seed or a "
                         "np.random.Generator")


@dataclass
class NeuralProsodyModel:
    """Dilated 1-D CNN from f^p (gesture rate) to a per-frame Gaussian over f^g; see the module.

    Parameters
    ----------
    channels, kernel, n_layers : int
        Width, kernel length (frames) and depth (dilations 1, 2, 4, …).
    max_epochs, patience : int
        Epoch limit and early-stopping patience (epochs without a better held-out NLL).
    lr, weight_decay : float
        Adam's step size and L2 penalty.
    chunk, batch : int
        Training windows of ``chunk`` frames, ``batch`` of them per step; an epoch is
        ``max(4, ceil(n_train_frames / (chunk · batch)))`` steps.
    held_out : float in (0, 0.5]
        Fraction at the end of each training recording held out for early stopping.
    n_threads : int
        torch threads during fit and predict.

    Attributes
    ----------
    params_ : dict name -> ndarray (shapes of :func:`_param_shapes`)
    x_mean_, x_scale_ : ndarray (3,) ; y_mean_, y_scale_ : ndarray (6,)
    history_ : dict — ``train_nll``/``val_nll`` per epoch, ``best_epoch``, ``epochs``, ``seed``
        (no timings: the same seed writes the same files; bench/bench_neural.py times it)
    """

    channels: int = NEURAL_DEFAULTS["channels"]
    kernel: int = NEURAL_DEFAULTS["kernel"]
    n_layers: int = NEURAL_DEFAULTS["n_layers"]
    max_epochs: int = NEURAL_DEFAULTS["max_epochs"]
    patience: int = NEURAL_DEFAULTS["patience"]
    lr: float = NEURAL_DEFAULTS["lr"]
    weight_decay: float = NEURAL_DEFAULTS["weight_decay"]
    chunk: int = NEURAL_DEFAULTS["chunk"]
    batch: int = NEURAL_DEFAULTS["batch"]
    held_out: float = NEURAL_DEFAULTS["held_out"]
    n_threads: int = NEURAL_DEFAULTS["n_threads"]
    params_: dict | None = None
    x_mean_: np.ndarray | None = None
    x_scale_: np.ndarray | None = None
    y_mean_: np.ndarray | None = None
    y_scale_: np.ndarray | None = None
    history_: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ spec

    def spec(self) -> dict:
        return {k: getattr(self, k) for k in NEURAL_DEFAULTS}

    def _check_spec(self) -> None:
        for k in ("channels", "kernel", "n_layers", "max_epochs", "patience", "chunk", "batch",
                  "n_threads"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ParameterError(f"NeuralProsodyModel({k}={v!r}): must be a positive integer")
        if not 0 < self.held_out <= 0.5:
            raise ParameterError(f"NeuralProsodyModel(held_out={self.held_out!r}): choose a "
                                 "fraction in (0, 0.5]")
        if not (self.lr > 0 and self.weight_decay >= 0):
            raise ParameterError("NeuralProsodyModel: lr must be > 0 and weight_decay >= 0")

    # ------------------------------------------------------------------ fit

    def fit(self, prosody_at_gesture_rate: Sequence[np.ndarray],
            gesture_features: Sequence[np.ndarray], random_state=0) -> "NeuralProsodyModel":
        """Fit on training recordings: f^p (T_r, 3) at the gesture rate, f^g (T_r, 6) of the same
        frames. ``random_state``: int or ``np.random.Generator`` (the only source of randomness)."""
        import torch  # late: torch's start-up is paid only where a neural model is trained

        self._check_spec()
        X, Y = _check_training(prosody_at_gesture_rate, gesture_features)
        n_val = [max(1, int(round(self.held_out * x.shape[0]))) for x in X]
        tr_x = [x[:-v] for x, v in zip(X, n_val)]
        tr_y = [y[:-v] for y, v in zip(Y, n_val)]
        if min(x.shape[0] for x in tr_x) < 2:
            raise ParameterError("a training recording is too short to hold out "
                                 f"{self.held_out:.0%} of it for early stopping")
        allx, ally = np.concatenate(tr_x), np.concatenate(tr_y)
        self.x_mean_, self.x_scale_ = allx.mean(0), _scale(allx)
        self.y_mean_, self.y_scale_ = ally.mean(0), _scale(ally)
        seed = _seed(random_state)
        with _TorchSettings(torch, self.n_threads):
            torch.manual_seed(seed)
            gen = torch.Generator().manual_seed(seed)
            net = _build(torch, self.channels, self.kernel, self.n_layers).float()
            opt = torch.optim.Adam(net.parameters(), lr=self.lr, weight_decay=self.weight_decay)
            xs = [torch.from_numpy(self._xs(x).T.astype(np.float32)) for x in tr_x]
            ys = [torch.from_numpy(self._ys(y).T.astype(np.float32)) for y in tr_y]
            vx = [torch.from_numpy(self._xs(x[-v:]).T.astype(np.float32)[None]) for x, v in zip(X, n_val)]
            vy = [torch.from_numpy(self._ys(y[-v:]).T.astype(np.float32)[None]) for y, v in zip(Y, n_val)]
            lengths = np.array([x.shape[1] for x in xs])
            n_train = int(lengths.sum())
            steps = max(4, int(np.ceil(n_train / (self.chunk * self.batch))))
            L = int(min(self.chunk, lengths.min()))
            weights = torch.tensor(lengths / lengths.sum())
            best, best_state, best_epoch, since = np.inf, None, 0, 0
            hist_t, hist_v = [], []
            for epoch in range(self.max_epochs):
                net.train()
                tot = 0.0
                for _ in range(steps):
                    rec = torch.multinomial(weights, self.batch, replacement=True, generator=gen)
                    bx, by = [], []
                    for r in rec.tolist():
                        hi = int(lengths[r]) - L
                        s = int(torch.randint(0, hi + 1, (1,), generator=gen)) if hi > 0 else 0
                        bx.append(xs[r][:, s:s + L])
                        by.append(ys[r][:, s:s + L])
                    loss = _nll(torch, *net(torch.stack(bx)), torch.stack(by))
                    opt.zero_grad()
                    loss.backward()
                    opt.step()
                    tot += float(loss.detach())
                net.eval()
                with torch.no_grad():
                    v = sum(float(_nll(torch, *net(a), b)) * b.shape[2] for a, b in zip(vx, vy))
                    v /= sum(b.shape[2] for b in vy)
                hist_t.append(tot / steps)
                hist_v.append(v)
                if best_state is None or v < best - 1e-6:
                    best, since = v, 0
                    best_state = {k: t.detach().numpy().copy() for k, t in net.state_dict().items()}
                    best_epoch = epoch
                else:
                    since += 1
                    if since >= self.patience:
                        break
        self.params_ = best_state
        self.history_ = {"train_nll": hist_t, "val_nll": hist_v, "best_epoch": int(best_epoch),
                         "epochs": len(hist_v), "seed": str(seed)}
        return self

    def _xs(self, x):
        return (np.asarray(x, np.float64) - self.x_mean_) / self.x_scale_

    def _ys(self, y):
        return (np.asarray(y, np.float64) - self.y_mean_) / self.y_scale_

    # ------------------------------------------------------------------ predict

    def predict(self, prosody_at_gesture_rate) -> tuple[np.ndarray, np.ndarray]:
        """Per-frame Gaussian over f^g for prosody (T, 3) at the gesture rate.

        Returns
        -------
        mean : ndarray (T, 6) — degrees and degrees/frame (f^g's units)
        var : ndarray (T, 6) — its diagonal variance, same units squared
        """
        import torch  # late: see the module docstring

        if self.params_ is None:
            raise ModelError("NeuralProsodyModel is not fitted: call fit() or load()")
        x = np.asarray(prosody_at_gesture_rate, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != _N_IN or x.shape[0] < 1:
            raise ParameterError(f"prosody must have shape (n_frames, {_N_IN}) at the gesture "
                                 f"rate, got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ParameterError("prosody contains NaN or inf")
        with _TorchSettings(torch, self.n_threads), torch.no_grad():
            net = _build(torch, self.channels, self.kernel, self.n_layers).float()
            net.load_state_dict({k: torch.from_numpy(np.asarray(v, np.float32))
                                 for k, v in self.params_.items()})
            net.eval()
            mu, logvar = net(torch.from_numpy(self._xs(x).T.astype(np.float32)[None]))
            mu = mu[0].numpy().T.astype(np.float64)
            var = np.exp(logvar[0].numpy().T.astype(np.float64))
        return mu * self.y_scale_ + self.y_mean_, var * self.y_scale_ ** 2

    # ------------------------------------------------------------------ files

    def save(self, base) -> None:
        """``<base>.npz`` (parameters, standardisers) and ``<base>.json`` (spec, shapes)."""
        if self.params_ is None:
            raise ModelError("NeuralProsodyModel is not fitted: nothing to save")
        base = Path(base)
        arrays = {f"param/{k}": v for k, v in self.params_.items()}
        arrays.update(x_mean=self.x_mean_, x_scale=self.x_scale_, y_mean=self.y_mean_,
                      y_scale=self.y_scale_)
        base.parent.mkdir(parents=True, exist_ok=True)
        np.savez(base.with_name(base.name + ".npz"), **arrays)
        meta = {"class": "NeuralProsodyModel", "version": NEURAL_VERSION, "spec": self.spec(),
                "history": self.history_,
                "shapes": {k: list(np.shape(v)) for k, v in arrays.items()}}
        base.with_name(base.name + ".json").write_text(json.dumps(meta, indent=2, sort_keys=True)
                                                       + "\n")

    @classmethod
    def load(cls, base) -> "NeuralProsodyModel":
        """Read :meth:`save`'s files; every array's shape is checked against the spec."""
        base = Path(base)
        jpath, npath = base.with_name(base.name + ".json"), base.with_name(base.name + ".npz")
        hint = "retrain the neural baseline (analysis.models.neural.train_neural, notebook 05b)"
        for p in (jpath, npath):
            if not p.is_file():
                raise ModelError(f"model file {p} is missing: {hint}")
        try:
            meta = json.loads(jpath.read_text(encoding="utf-8"))
            spec = {k: meta["spec"][k] for k in NEURAL_DEFAULTS}
        except (ValueError, KeyError, TypeError) as exc:
            raise ModelError(f"{jpath} cannot be read ({type(exc).__name__}: {exc}); {hint}"
                             ) from None
        if meta.get("class") != "NeuralProsodyModel" or meta.get("version") != NEURAL_VERSION:
            raise ModelError(f"{jpath} holds {meta.get('class')!r} version {meta.get('version')!r}"
                             f", expected 'NeuralProsodyModel' version {NEURAL_VERSION}; {hint}")
        try:
            with np.load(npath, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except Exception as exc:  # zipfile.BadZipFile, ValueError, OSError ...
            raise ModelError(f"{npath} is truncated or corrupt ({type(exc).__name__}); {hint}"
                             ) from None
        model = cls(**spec)
        want = {f"param/{k}": v for k, v in
                _param_shapes(model.channels, model.kernel, model.n_layers).items()}
        want.update(x_mean=(_N_IN,), x_scale=(_N_IN,), y_mean=(_N_OUT,), y_scale=(_N_OUT,))
        got = {k: tuple(v.shape) for k, v in arrays.items()}
        if got != want:
            bad = sorted(set(want) ^ set(got)) or [k for k in want if want[k] != got[k]]
            raise ModelError(f"{npath} does not match the architecture in {jpath} (arrays "
                             f"{bad[:4]} missing, extra or of the wrong shape); {hint}")
        if not all(np.all(np.isfinite(v)) for v in arrays.values()):
            raise ModelError(f"{npath} holds NaN or inf parameters; {hint}")
        model.params_ = {k[len("param/"):]: v for k, v in arrays.items() if k.startswith("param/")}
        model.x_mean_, model.x_scale_ = arrays["x_mean"], arrays["x_scale"]
        model.y_mean_, model.y_scale_ = arrays["y_mean"], arrays["y_scale"]
        model.history_ = meta.get("history", {})
        return model


def _nll(torch, mu, logvar, y):
    """Mean Gaussian negative log-likelihood per value (constant ½ log 2π dropped)."""
    return 0.5 * torch.mean(logvar + (y - mu) ** 2 * torch.exp(-logvar))


def _scale(a: np.ndarray) -> np.ndarray:
    s = a.std(axis=0)
    s[s < 1e-12] = 1.0
    return s


def _check_training(xs, ys):
    if len(xs) != len(ys) or not len(xs):
        raise ParameterError(f"NeuralProsodyModel.fit: give one prosody stream per training "
                             f"recording ({len(xs)} prosody vs {len(ys)} targets)")
    X, Y = [], []
    for i, (x, y) in enumerate(zip(xs, ys)):
        x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
        if x.ndim != 2 or x.shape[1] != _N_IN or y.ndim != 2 or y.shape[1] != _N_OUT:
            raise ParameterError(f"NeuralProsodyModel.fit: recording {i} has prosody {x.shape} "
                                 f"and gesture features {y.shape}; expected (T, {_N_IN}) and "
                                 f"(T, {_N_OUT})")
        if x.shape[0] != y.shape[0]:
            raise ParameterError(f"NeuralProsodyModel.fit: recording {i} has {x.shape[0]} prosody "
                                 f"frames but {y.shape[0]} gesture frames; resample prosody to "
                                 "the gesture rate (to_gesture_rate) first")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ParameterError(f"NeuralProsodyModel.fit: recording {i} contains NaN or inf")
        X.append(x)
        Y.append(y)
    return X, Y


def train_neural(prosody_at_gesture_rate: Sequence[np.ndarray],
                 gesture_features: Sequence[np.ndarray], *, random_state=0,
                 **params) -> NeuralProsodyModel:
    """Fit a :class:`NeuralProsodyModel` (``params``: its hyper-parameters, defaults
    :data:`NEURAL_DEFAULTS`) on the training split's f^p at the gesture rate and f^g."""
    unknown = set(params) - set(NEURAL_DEFAULTS)
    if unknown:
        raise ParameterError(f"unknown neural parameters {sorted(unknown)}: choose from "
                             f"{sorted(NEURAL_DEFAULTS)}")
    return NeuralProsodyModel(**params).fit(prosody_at_gesture_rate, gesture_features,
                                            random_state=random_state)
