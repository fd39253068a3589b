"""The paper's two-level LSTM engine model in three forms of one network: torch (training),
numpy (step by step, for the estimator) and CasADi (symbolic, for the NMPC). See docs/lstm_model.md."""
from .artifact import ARTIFACT_VERSION, DEFAULT_ARTIFACT, Artifact, load_artifact
from .numpy_model import NumpyLstm

__all__ = ["DEFAULT_ARTIFACT", "ARTIFACT_VERSION", "Artifact", "load_artifact", "NumpyLstm"]
