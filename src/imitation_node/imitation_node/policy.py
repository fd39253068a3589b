"""The imitation policy artifact (JSON + npz, readable without torch) and its numpy form.

The network is FC(n_fc)+ReLU -> LSTM(n_lstm) -> FC(n_fc)+ReLU -> FC(3), linear output, on
z-scored features, predicting z-scored commands. Weights are stored as torch names them (gates
i, f, g, o; FC weights out x in, z = W @ v + b), like engine_lstm's artifact.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from engine_lstm.artifact import file_sha256, read_arrays

from .features import FEATURE_NAMES, OUTPUT_NAMES

POLICY_VERSION = 1
KIND = "imitation_policy"
DEFAULT_POLICY = Path(__file__).resolve().parent / "models" / "policy"
# the clone of the speed-aware NMPC, trained with DAgger rounds (collect-imitation --dagger)
SPEED_POLICY = Path(__file__).resolve().parent / "models" / "policy_speed"
COMMITTED = {"paper": DEFAULT_POLICY, "speed_aware": SPEED_POLICY}
WEIGHT_NAMES = ("fc_in_W", "fc_in_b", "lstm_Wih", "lstm_Whh", "lstm_b", "fc_hidden_W",
                "fc_hidden_b", "fc_out_W", "fc_out_b")
NORM_NAMES = ("x_mean", "x_std", "y_mean", "y_std")


class PolicyError(ValueError):
    """A policy folder that cannot be used; the message says why."""


@dataclass(frozen=True)
class PolicyArchitecture:
    n_fc: int = 32
    n_lstm: int = 32
    relu_output: bool = False      # linear output layer; only False is supported (see docs)

    def __post_init__(self):
        if self.n_fc < 1 or self.n_lstm < 1:
            raise ValueError(f"layer sizes must be >= 1, got FC {self.n_fc}, LSTM {self.n_lstm}")
        if self.relu_output:
            raise ValueError("relu_output is not supported: the policy's output layer is linear")

    @property
    def n_in(self) -> int:
        return len(FEATURE_NAMES)

    @property
    def n_out(self) -> int:
        return len(OUTPUT_NAMES)

    def shapes(self) -> dict[str, tuple[int, ...]]:
        F, H, n, m = self.n_fc, self.n_lstm, self.n_in, self.n_out
        return {"fc_in_W": (F, n), "fc_in_b": (F,), "lstm_Wih": (4 * H, F),
                "lstm_Whh": (4 * H, H), "lstm_b": (4 * H,), "fc_hidden_W": (F, H),
                "fc_hidden_b": (F,), "fc_out_W": (m, F), "fc_out_b": (m,),
                "x_mean": (n,), "x_std": (n,), "y_mean": (m,), "y_std": (m,)}


@dataclass
class PolicyArtifact:
    arch: PolicyArchitecture
    x_mean: np.ndarray
    x_std: np.ndarray
    y_mean: np.ndarray
    y_std: np.ndarray
    weights: dict[str, np.ndarray]
    training: dict = field(default_factory=dict)
    dataset_sha256: str = ""
    metrics: dict = field(default_factory=dict)
    version: int = POLICY_VERSION

    def arrays(self) -> dict[str, np.ndarray]:
        d = {k: self.weights[k] for k in WEIGHT_NAMES}
        d.update(x_mean=self.x_mean, x_std=self.x_std, y_mean=self.y_mean, y_std=self.y_std)
        return {k: np.asarray(v, dtype=np.float64) for k, v in d.items()}

    @property
    def identity(self) -> str:
        """Short hash naming this policy (ControllerStatus.calibration, results)."""
        h = hashlib.sha256()
        for k, v in sorted(self.arrays().items()):
            h.update(k.encode())
            h.update(np.ascontiguousarray(v).tobytes())
        return h.hexdigest()[:12]

    def save(self, folder: str | Path) -> Path:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        np.savez(folder / "weights.npz", **self.arrays())
        meta = dict(version=self.version, kind=KIND, architecture=asdict(self.arch),
                    input_names=list(FEATURE_NAMES), output_names=list(OUTPUT_NAMES),
                    identity=self.identity, training=self.training,
                    dataset_sha256=self.dataset_sha256, metrics=self.metrics,
                    weights_sha256=file_sha256(folder / "weights.npz"))
        (folder / "policy.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        return folder


def load_policy(folder: str | Path) -> PolicyArtifact:
    """Read and check a policy folder (policy.json + weights.npz), or a committed policy by
    name (COMMITTED); PolicyError says why not."""
    folder = COMMITTED.get(str(folder), Path(folder)) if str(folder) else DEFAULT_POLICY
    try:
        meta = json.loads((folder / "policy.json").read_text())
    except FileNotFoundError:
        raise PolicyError(f"{folder}: not a policy artifact (policy.json missing)") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PolicyError(f"{folder}/policy.json: not JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("kind") != KIND:
        kind = meta.get("kind") if isinstance(meta, dict) else None
        raise PolicyError(f"{folder}: not an imitation policy (kind {kind!r})")
    if meta.get("version") != POLICY_VERSION:
        raise PolicyError(f"{folder}: policy version {meta.get('version')!r} "
                          f"(this code reads {POLICY_VERSION})")
    if list(meta.get("input_names", [])) != list(FEATURE_NAMES) \
            or list(meta.get("output_names", [])) != list(OUTPUT_NAMES):
        raise PolicyError(f"{folder}: inputs/outputs {meta.get('input_names')} -> "
                          f"{meta.get('output_names')} are not this code's {list(FEATURE_NAMES)} "
                          f"-> {list(OUTPUT_NAMES)}")
    npz_path = folder / "weights.npz"
    if not npz_path.exists():
        raise PolicyError(f"{folder}: weights.npz missing")
    if meta.get("weights_sha256") != file_sha256(npz_path):
        raise PolicyError(f"{folder}: weights.npz does not match policy.json (hash differs)")
    try:
        arch = PolicyArchitecture(**meta["architecture"])
    except (KeyError, TypeError, ValueError) as exc:
        raise PolicyError(f"{folder}: unreadable policy ({exc})") from None
    arrays = read_arrays(npz_path, arch.shapes(), ("x_std", "y_std"), PolicyError)
    art = PolicyArtifact(arch, arrays["x_mean"], arrays["x_std"], arrays["y_mean"],
                         arrays["y_std"], {k: arrays[k] for k in WEIGHT_NAMES},
                         meta.get("training", {}), meta.get("dataset_sha256", ""),
                         meta.get("metrics", {}), meta["version"])
    if meta.get("identity") not in (None, art.identity):
        raise PolicyError(f"{folder}: identity {meta.get('identity')} does not match the "
                          f"weights ({art.identity})")
    return art


class NumpyPolicy:
    """One cycle at a time in physical units: u = step(x). Allocation-free.

    The z-scoring is folded into the first and last layers, the two gate matrices are fused into
    one [W_ih | W_hh] product, and the sigmoid gates use sigmoid(a) = (1 + tanh(a/2)) / 2 with the
    1/2 folded into their rows, so one tanh covers all four gates. Gate rows are reordered to
    i, f, o (sigmoids) then g.
    """

    def __init__(self, art: PolicyArtifact):
        self.art = art
        w = art.weights
        F, H = art.arch.n_fc, art.arch.n_lstm
        self.F, self.H = F, H
        W1 = w["fc_in_W"] / art.x_std[None, :]
        self.W1 = np.ascontiguousarray(W1)
        self.b1 = w["fc_in_b"] - W1 @ art.x_mean
        order = np.r_[0:H, H:2 * H, 3 * H:4 * H, 2 * H:3 * H]        # i, f, o, g
        scale = np.r_[np.full(3 * H, 0.5), np.ones(H)]
        Wg = np.hstack([w["lstm_Wih"], w["lstm_Whh"]])[order] * scale[:, None]
        self.Wg = np.ascontiguousarray(Wg)
        self.bg = w["lstm_b"][order] * scale
        self.W2, self.b2 = np.ascontiguousarray(w["fc_hidden_W"]), w["fc_hidden_b"].copy()
        self.W3 = np.ascontiguousarray(w["fc_out_W"] * art.y_std[:, None])
        self.b3 = w["fc_out_b"] * art.y_std + art.y_mean
        self.x = np.zeros(art.arch.n_in)
        self.zh = np.zeros(F + H)                  # [FC1 output | h]
        self.z1, self.h = self.zh[:F], self.zh[F:]
        self.c = np.zeros(H)
        self.g = np.zeros(4 * H)
        self.sig = self.g[:3 * H]
        self.gi, self.gf, self.go, self.gg = (self.g[:H], self.g[H:2 * H], self.g[2 * H:3 * H],
                                              self.g[3 * H:])
        self.tmp = np.zeros(H)
        self.z2 = np.zeros(F)
        self.y = np.zeros(art.arch.n_out)

    def reset(self, h=None, c=None) -> None:
        """Zero recurrent state (the start of a run), or the one given (in torch's layout)."""
        self.h[:] = 0.0 if h is None else h
        self.c[:] = 0.0 if c is None else c

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.h.copy(), self.c.copy()

    def step(self, x) -> np.ndarray:
        """Command for one cycle from the feature vector x (physical units). Returns a view of
        an internal buffer: copy it to keep it past the next step."""
        self.x[:] = x
        np.dot(self.W1, self.x, out=self.z1)
        self.z1 += self.b1
        np.maximum(self.z1, 0.0, out=self.z1)
        g = self.g
        np.dot(self.Wg, self.zh, out=g)
        g += self.bg
        np.tanh(g, out=g)
        self.sig *= 0.5
        self.sig += 0.5
        c, tmp = self.c, self.tmp
        c *= self.gf
        np.multiply(self.gi, self.gg, out=tmp)
        c += tmp
        np.tanh(c, out=tmp)
        np.multiply(self.go, tmp, out=self.h)
        np.dot(self.W2, self.h, out=self.z2)
        self.z2 += self.b2
        np.maximum(self.z2, 0.0, out=self.z2)
        np.dot(self.W3, self.z2, out=self.y)
        self.y += self.b3
        return self.y

    def simulate(self, X: np.ndarray, h0=None, c0=None) -> np.ndarray:
        """Open loop over a feature sequence X (N x 5) from the given (or zero) state."""
        self.reset(h0, c0)
        Y = np.empty((len(X), self.art.arch.n_out))
        for k in range(len(X)):
            Y[k] = self.step(X[k])
        return Y
