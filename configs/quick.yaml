# The README default (`evoloco evolve`): a small SPANN study that finishes on a laptop CPU in a few
# minutes. Same creature and algorithm as the thesis, fewer and shorter evaluations.
#
#   evoloco evolve                                   # this config
#   evoloco evolve --set evolution.generations=100   # longer
creature: {}
evolution:
  population: 30
  generations: 15
  steps: 100            # 2 s of simulated time per evaluation (the thesis: 500 steps, of a length it does not give)
  num_hidden: 15
study:
  seeds: [0, 1]
  architectures: [NNType0, NNType3]
  algorithms: [spann]
algorithms: {}
run:
  chunk: 5
  checkpoint_every: 10
