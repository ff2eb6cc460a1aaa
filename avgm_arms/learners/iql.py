"""IQL: independent Q-learners, each trained on the team reward (no mixer)."""

from avgm_arms.learners.base import ValueLearner


class IQLLearner(ValueLearner):
    mixer_name = "none"
