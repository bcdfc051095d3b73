"""The forest seed ranges: one home, so training, validation, evaluation, the export's checks
and the calibration never fly the same forest. A forest is drawn from its episode seed
(SPEC §1), so disjoint ranges are disjoint forests. Python 3.6 (the onboard side imports
``deepflight.common``)."""

TRAIN_SEED_LIMIT = 1_000_000  # training forests: seeds 0 .. below this
EVAL_SEED_BASE = 1_000_000  # evaluation (Table I, sitl-eval, the demo): from here up
VALIDATION_SEED_BASE = 2_000_000  # held-out validation while training
CALIBRATION_SEED_BASE = 3_000_000  # the int8 export's calibration frames
HELDOUT_SEED_BASE = 3_100_000  # the export's held-out check frames
BASELINE_SEED_BASE = 5_000_000  # density calibration and the 500-episode baselines
