"""Policies: the straight-line and random baselines, evaluation against the paper's
Table I and Fig. 8, and (in progress) the DQN.
"""
