"""VDN: Q_tot = sum_i Q_i (Sunehag et al. 2018)."""

from avgm_arms.learners.base import ValueLearner


class VDNLearner(ValueLearner):
    mixer_name = "vdn"
