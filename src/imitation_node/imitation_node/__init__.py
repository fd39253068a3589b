"""Imitative LSTM-NMPC (paper section "NMPC Imitative Controller"): data from the running NMPC,
an FC-LSTM-FC-FC policy trained to clone it, and the node that runs it. See docs/imitation.md."""
