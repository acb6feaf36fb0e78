# The study of thesis chapter 3 cut down for a 2-core CPU: all four algorithms x all four
# architectures, as configs/thesis.yaml, with fewer seeds, generations, control steps and a
# smaller population. Its report (comparisons.md, tables/*.csv) has every comparison table.
# Measured on a 2-core CPU (C MuJoCo 4.1.0, jax 0.10.2, load 0.3-1.8), with NSGA-II and GDE3 beside
# the four: 64.5 s of evolution, 104 s wall with compiling, the report and the video; its report
# and the command: docs/thesis_small_report/.
#
#   evoloco study thesis_small
creature: {}
evolution:
  population: 20        # the thesis: 30 (about twice H + 1 = 16)
  generations: 15       # the thesis: 1000
  steps: 50             # 1 s of simulated time per evaluation (the thesis: 500 steps, of a length it does not give)
  num_hidden: 15
study:
  seeds: [0, 1, 2, 3]   # the thesis: 10
  architectures: [NNType0, NNType1, NNType2, NNType3]
  algorithms: [spann, pde, sde, weighted_sum]
algorithms: {}
run:
  name: thesis_small
  chunk: 5
  checkpoint_every: 5
