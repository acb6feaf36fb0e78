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
evolution: {population: 12, generations: 6, steps: 20, num_hidden: 15, evaluations: 1,
  aggregate: mean}
study:
  seeds: [0, 1]
  architectures: [NNType0, NNType1, NNType2, NNType3]
  algorithms: [spann, pde, sde, weighted_sum]
algorithms: {}
run: {out_dir: runs, name: stopped, chunk: 2, max_batch: null, devices: null, checkpoint_every: 0,
  fronts_every: 2, stop_after: 3, video: false, plots: false, progress: false, video_width: 640,
  video_height: 480, fps: 30}
