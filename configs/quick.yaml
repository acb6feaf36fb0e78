# The README default (`evoloco evolve`): a small SPANN study, the same creature and algorithm as
# the thesis with fewer and shorter evaluations. Measured on a 2-core CPU (C MuJoCo 4.1.0, load
# 1.1-1.3): 9.7 s of evolution, 29.6 s wall with compiling, the report and the video
# (docs/quick_run/README.md).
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
