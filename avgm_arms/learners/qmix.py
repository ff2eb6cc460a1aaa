"""QMIX: a monotonic hypernetwork mixer conditioned on the global state (Rashid et al. 2018)."""

from avgm_arms.learners.base import ValueLearner


class QMIXLearner(ValueLearner):
    mixer_name = "qmix"
