# Per-arm tuning spec (one arm per run: the scenes must share their robot).
#   cbf-filter tune config/sweeps/tune_blocks.yaml --out out/panda_filter.yaml
# Replace the scene list with the cells of your arm; add seeds for evidence
# (5 per set here keeps it to minutes on two cores).
name: tune_panda
scenes: [panda_block]
methods: [sampled_cbf]
seeds: {start: 0, count: 5}
grid:
  kappa: [50.0, 100.0]
  verify_rounds: [1, 3]
