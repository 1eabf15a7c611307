# Per-arm tuning spec for the Panda (one arm per run: the scenes must share
# their robot). Add your cells to `scenes` and seeds for more evidence; this
# small grid (2 methods x 4 sets x 3 seeds = 24 trials) takes minutes.
#   cbf-filter tune config/sweeps/tune_panda.yaml --out out/panda_filter.yaml --check
name: tune_panda
scenes: [panda_block]
methods: [sampled_cbf, linearized_sdf]
seeds: {start: 0, count: 3}
grid:
  kappa: [50.0, 100.0]
  margin: [0.003, 0.005]
