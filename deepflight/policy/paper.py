"""The paper's published results (Madaan et al., "Deep Flight", Table I and Fig. 8)."""

# policy -> (obstacles encountered, crashes, avoidance rate); about 50 episodes each.
TABLE_I = {
    "straight": (93, 49, 0.47),
    "random": (132, 50, 0.62),
    "dqn": (486, 21, 0.96),
}

# Fig. 8, read off the curves: distance (m) by which the given share of UAVs had crashed.
FIG8 = {
    "straight": "80 % crashed within 12 m",
    "random": "80 % crashed within 25 m",
    "dqn": "about 60 % still flying after 50 m",
}
