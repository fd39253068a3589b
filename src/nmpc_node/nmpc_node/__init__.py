"""LSTM engine model (torch training, numpy and CasADi forms), the state estimator and the NMPC."""
