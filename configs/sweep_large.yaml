# Large-population sweep: the same SPANN study at populations from the thesis's
# 30 up to 30,000, one study (and run directory) per population, each on one accelerator.
# The non-dominated set stays at most H + 1 = 16 wide, so large populations mostly add children.
#
# Cost: sum of population x seeds x steps x generations = 20 x 500 x 3 x 33,330 = 1.0e9 control
# steps; at the ~215,000 control steps/s of MJX (impl jax) on one H100
# (benchmarks/results/throughput_jax_h100.json) about 80 minutes, nearly all of it the 30,000 point.
#
#   evoloco study sweep_large                                        # GPU; runs/sweep_large/*
#   evoloco study sweep_large --set 'sweep.evolution.population=[30,3000]'
#   evoloco study sweep_large --set 'sweep.evolution.population=[100000]' --set study.seeds=[0]
#   evoloco study --resume runs/sweep_large                          # continue a stopped sweep
creature: {}
evolution:
  generations: 20
  steps: 500
  num_hidden: 15
study:
  seeds: [0, 1, 2]
  architectures: [NNType3]
  algorithms: [spann]
sweep:
  evolution.population: [30, 300, 3000, 30000]
run:
  name: sweep_large
  chunk: 5
  checkpoint_every: 5
