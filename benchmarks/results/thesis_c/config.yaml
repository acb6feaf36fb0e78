creature:
  torso_size: [0.04, 0.02, 0.01]
  torso_mass: 0.001
  limb_size: 0.01
  limb_mass: 0.0005
  joint_range: [0.0, 1.57]
  max_speed: 5.0
  servo_gain: 0.0002
  torque_limit: 0.002
  joint_damping: 0.0
  armature: 1.0e-06
  friction: 1.0
  contact_timeconst: 0.01
  contact_dampratio: 1.0
  self_collision: false
  timestep: 0.005
  substeps: 4
  integrator: implicitfast
  solver: newton
  iterations: 20
  ls_iterations: 10
  tolerance: 1.0e-08
  cone: pyramidal
  impl: c
  deterministic: none
evolution: {population: 30, generations: 1000, steps: 500, num_hidden: 15, evaluations: 1,
  aggregate: mean}
study:
  seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
  architectures: [NNType0, NNType1, NNType2, NNType3]
  algorithms: [spann, pde, sde, weighted_sum]
algorithms: {}
run: {out_dir: ../../benchmarks/results, name: thesis_c, chunk: 1, max_batch: 4800,
  devices: null, checkpoint_every: 5, fronts_every: 10, stop_after: null, video: true,
  plots: true, progress: false, video_width: 640, video_height: 480, fps: 30}
