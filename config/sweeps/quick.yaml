# A short sweep (40 trials of 1.5 s simulated time) for trying the machinery
# and for the speed-up figure of docs/benchmarks.md ("Sweeps"):
#   cbf-filter sweep config/sweeps/quick.yaml --workers 2 --baseline --out out/quick.jsonl
name: quick
scenes: [panda_block, ur5_block]
methods: [sampled_cbf, linearized_sdf]
seeds: {start: 0, count: 5}
trial: {time_limit: 1.5}
grid:
  kappa: [50.0, 100.0]
