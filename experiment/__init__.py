"""The experiment harness: runs, sweeps, logs and figures around the agents.

It imports `agents` and `envs`; neither of them ever imports it.
"""
