# The study of thesis chapter 3 cut down for a 2-core CPU: all four algorithms x all four
# architectures, as configs/thesis.yaml, with fewer seeds, generations, control steps and a
# smaller population. Its report (comparisons.md, tables/*.csv) has every comparison table.
# Measured on a 2-core Xeon (MJX-JAX, jax 0.10.2): 755.7 s of evolution, 14 min wall with compiling
# and the report (benchmarks/results/thesis_small_cpu.json); its report: docs/thesis_small_report/.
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
