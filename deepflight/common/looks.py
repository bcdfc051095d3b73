"""The names of SPEC §1's looks: one home, for the command line (which runs on the Jetson's
Python 3.6 and must not import the simulator) and for :mod:`deepflight.sim.looks`."""

LOOKS = ("plain", "randomized", "unseen")
DEFAULT_LOOKS = "plain"
TRAINING_LOOKS = ("plain", "randomized")  # what `train` may fly; `unseen` is held out for evaluation
