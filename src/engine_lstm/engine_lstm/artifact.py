"""The versioned model artifact: weights, normalisation, architecture, training settings and the
data set's hash, readable without torch (a JSON file and an .npz of float64 arrays)."""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

ARTIFACT_VERSION = 1
# The committed model (trained by `engine-mpc train-model`), shipped as package data.
DEFAULT_ARTIFACT = Path(__file__).resolve().parent / "models" / "lstm"
# The committed speed-aware model (speed as a 4th input, trained over 1000-2000 rpm).
SPEED_ARTIFACT = Path(__file__).resolve().parent / "models" / "lstm_speed"
# Committed models by name: wherever an artifact folder is asked for, a name will do.
COMMITTED = {"paper": DEFAULT_ARTIFACT, "speed_aware": SPEED_ARTIFACT}


def resolve_artifact(spec: str | Path | None) -> Path:
    """'' / None: the paper's model; a name of COMMITTED (or `specialist_<rpm>`, the benchmark
    models trained at one speed): that committed model; anything else: a folder path."""
    s = str(spec or "")
    if not s:
        return DEFAULT_ARTIFACT
    if s in COMMITTED:
        return COMMITTED[s]
    if s.startswith("specialist_") and "/" not in s:
        return DEFAULT_ARTIFACT.parent / s
    return Path(s)
INPUT_NAMES = ("fq_mg", "soi_cad_atdc", "vgt_pct")
OUTPUT_NAMES = ("torque_nm", "p_man_pa", "nox_ppm")
# network (a): u -> [torque, p_man]; network (b): [u, torque, p_man] -> nox
NET_A_OUTPUTS = (0, 1)
NET_B_OUTPUTS = (2,)
LAYERS = ("fc_in", "lstm", "fc_hidden", "fc_out")


@dataclass(frozen=True)
class Architecture:
    n_fc: int = 26           # FC(1,2,4,5) width
    n_lstm: int = 26         # LSTM(1,2) size
    speed_input: bool = False  # engine speed as a 4th input (off: the paper's model)
    relu_output: bool = False  # ReLU on the last FC layers (the paper's text; off, see docs)

    @property
    def input_names(self) -> tuple[str, ...]:
        return INPUT_NAMES + (("speed_rpm",) if self.speed_input else ())

    @property
    def n_u(self) -> int:
        return len(self.input_names)

    @property
    def n_x(self) -> int:
        """x = [h1, h2, c1, c2]."""
        return 4 * self.n_lstm


@dataclass
class Artifact:
    arch: Architecture
    u_mean: np.ndarray
    u_std: np.ndarray
    y_mean: np.ndarray
    y_std: np.ndarray
    # weights[net][name]: net in ("a", "b"); names fc_in_W, fc_in_b, lstm_Wih (4H x in),
    # lstm_Whh (4H x H), lstm_b (4H, gates in torch order i, f, g, o), fc_hidden_W/b, fc_out_W/b.
    # FC weights are (out x in): z = W @ v + b.
    weights: dict[str, dict[str, np.ndarray]]
    training: dict = field(default_factory=dict)
    dataset_sha256: str = ""
    metrics: dict = field(default_factory=dict)
    version: int = ARTIFACT_VERSION

    def save(self, folder: str | Path) -> Path:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        arrays = {f"{net}.{k}": v for net, w in self.weights.items() for k, v in w.items()}
        arrays.update(u_mean=self.u_mean, u_std=self.u_std, y_mean=self.y_mean, y_std=self.y_std)
        np.savez(folder / "weights.npz", **{k: np.asarray(v, dtype=np.float64)
                                            for k, v in arrays.items()})
        meta = dict(version=self.version, kind="engine_lstm", architecture=asdict(self.arch),
                    input_names=list(self.arch.input_names), output_names=list(OUTPUT_NAMES),
                    training=self.training, dataset_sha256=self.dataset_sha256,
                    metrics=self.metrics, weights_sha256=file_sha256(folder / "weights.npz"))
        (folder / "model.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        return folder

    @property
    def identity(self) -> str:
        """Short hash naming this model in statuses and results."""
        h = hashlib.sha256()
        for net in sorted(self.weights):
            for k in sorted(self.weights[net]):
                h.update(np.ascontiguousarray(self.weights[net][k]).tobytes())
        for a in (self.u_mean, self.u_std, self.y_mean, self.y_std):
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()[:12]


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class ArtifactError(ValueError):
    pass


def read_arrays(npz_path: Path, shapes: dict[str, tuple[int, ...]], scales: tuple[str, ...],
                error: type[Exception]) -> dict[str, np.ndarray]:
    """The float64 arrays of a weights file, each checked: present, of its shape, finite, and
    the normalisation `scales` positive; `error` says what is wrong, in one line."""
    try:
        with np.load(npz_path, allow_pickle=False) as npz:
            arrays = {k: np.asarray(npz[k], dtype=np.float64) for k in npz.files}
    except Exception as exc:   # zipfile, pickle, KeyError, TypeError: all mean "unreadable"
        raise error(f"{npz_path}: unreadable weights file ({type(exc).__name__}: {exc})") \
            from None
    for name, shape in shapes.items():
        if name not in arrays:
            raise error(f"{npz_path}: lacks '{name}'")
        if arrays[name].shape != shape:
            raise error(f"{npz_path}: '{name}' has shape {arrays[name].shape}, expected {shape}")
        if not np.all(np.isfinite(arrays[name])):
            raise error(f"{npz_path}: '{name}' holds non-finite values")
    if any(np.any(arrays[s] <= 0) for s in scales):
        raise error(f"{npz_path}: a normalisation scale is not positive")
    return arrays


def _expected_shapes(arch: Architecture) -> dict[str, tuple[int, ...]]:
    """Shape of every array of an artifact of `arch` (net (a) sees u; net (b) sees u, torque
    and P_man)."""
    H, F = arch.n_lstm, arch.n_fc
    shapes: dict[str, tuple[int, ...]] = dict(u_mean=(arch.n_u,), u_std=(arch.n_u,),
                                             y_mean=(len(OUTPUT_NAMES),), y_std=(len(OUTPUT_NAMES),))
    for net, n_in, n_out in (("a", arch.n_u, len(NET_A_OUTPUTS)),
                             ("b", arch.n_u + len(NET_A_OUTPUTS), len(NET_B_OUTPUTS))):
        shapes.update({f"{net}.fc_in_W": (F, n_in), f"{net}.fc_in_b": (F,),
                       f"{net}.lstm_Wih": (4 * H, F), f"{net}.lstm_Whh": (4 * H, H),
                       f"{net}.lstm_b": (4 * H,), f"{net}.fc_hidden_W": (F, H),
                       f"{net}.fc_hidden_b": (F,), f"{net}.fc_out_W": (n_out, F),
                       f"{net}.fc_out_b": (n_out,)})
    return shapes


def load_artifact(folder: str | Path) -> Artifact:
    """The artifact of `folder`, verified before anything computes with it: kind and version,
    the weights file against the SHA-256 that model.json records, every array's shape, finite
    values and positive scales. ArtifactError says, in one line, what is wrong. `folder` may
    be a committed model's name (resolve_artifact)."""
    folder = resolve_artifact(folder)
    try:
        meta = json.loads((folder / "model.json").read_text())
    except FileNotFoundError as exc:
        raise ArtifactError(f"{folder}: not a model artifact ({exc.filename} missing)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ArtifactError(f"{folder}/model.json: not a model description ({exc})") from None
    if not isinstance(meta, dict) or meta.get("kind") != "engine_lstm":
        kind = meta.get("kind") if isinstance(meta, dict) else None
        raise ArtifactError(f"{folder}: not an engine LSTM artifact (kind {kind!r})")
    if meta.get("version") != ARTIFACT_VERSION:
        raise ArtifactError(f"{folder}: artifact version {meta.get('version')} "
                            f"(this code reads {ARTIFACT_VERSION})")
    npz_path = folder / "weights.npz"
    if not npz_path.is_file():
        raise ArtifactError(f"{folder}: not a model artifact (weights.npz missing)")
    # the hash first: a damaged or edited weights file is refused before numpy parses it
    if meta.get("weights_sha256") != file_sha256(npz_path):
        raise ArtifactError(f"{npz_path}: does not match the SHA-256 recorded in model.json "
                            "(the file was changed or damaged; retrain or restore it)")
    try:
        arch = Architecture(**meta["architecture"])
    except (KeyError, TypeError) as exc:
        raise ArtifactError(f"{folder}/model.json: bad architecture ({exc})") from None
    arrays = read_arrays(npz_path, _expected_shapes(arch), ("u_std", "y_std"), ArtifactError)
    weights: dict[str, dict[str, np.ndarray]] = {"a": {}, "b": {}}
    for key, value in arrays.items():
        if "." in key:
            net, name = key.split(".", 1)
            weights.setdefault(net, {})[name] = value
    return Artifact(arch, arrays["u_mean"], arrays["u_std"], arrays["y_mean"], arrays["y_std"],
                    weights, meta.get("training", {}), meta.get("dataset_sha256", ""),
                    meta.get("metrics", {}), meta["version"])
