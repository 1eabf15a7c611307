# Random draws over FilterConfig and follower fields (seeded: the same draws
# every time), on top of a fixed part. A parameter set is one draw.
#   cbf-filter sweep config/sweeps/random_example.yaml --out out/random.jsonl
name: random_example
scenes: [window]
methods: [sampled_cbf]
seeds: {start: 0, count: 10}
filter: {structure: aligned}
follower: {replan: false}
random:
  count: 6
  seed: 0
  fields:
    margin: {uniform: [0.001, 0.002]}
    kappa: {log_uniform: [30.0, 300.0]}
    verify_rounds: {integers: [1, 3]}
    follower.velocity_scale: {choice: [0.3, 0.5]}
