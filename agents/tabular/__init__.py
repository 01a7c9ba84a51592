"""Tabular agents: numpy tables indexed by a Discrete observation; no TensorFlow anywhere below here."""
