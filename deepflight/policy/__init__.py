"""Policies: the straight-line and random baselines, evaluation against the paper's
Table I and Fig. 8, the DQN (network, replay memory, trainer) and its exports.
"""
