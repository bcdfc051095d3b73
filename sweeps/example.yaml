# An example sweep (deepflight sweep sweeps/example.yaml): two learning rates x two training
# seeds of the fast preset, four trials of 400 environment steps each, validated every 200 steps
# on 3 held-out forests with episodes cut at 200 steps (20 s), two trials at a time. Tiny
# budgets: it shows the machinery (run directories, early stopping, the ranking, resume) in
# about a minute on a 2-core machine; it trains nothing worth flying.
preset: fast
forest: [paper]
steps: 400
episode_steps: 200
set:
  learning_starts: 200
  buffer_size: 5000
  eval_every: 200
  eval_episodes: 3
  checkpoint_every: 200
  log_every: 100
search: grid
space:
  learning_rate: [2.5e-4, 1.0e-3]
seeds: [0, 1]
early_stop:
  scheduler: asha        # from 200 steps on, a trial below the better half at its rung stops
  grace_steps: 200
  reduction_factor: 2
concurrent: 2
