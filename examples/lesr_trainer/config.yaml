# TD3 with a LESR pair on Hopper-v5, as a torchrl trainer config (the layout of
# torchrl's sota-implementations/td3_trainer): torchrl's TD3 trainer, networks, loss,
# replay buffer, collector and CSV logger; from lesr-torchrl the env (`lesr_env`: the
# task's env under the LESR chain, the code file checked first) and the Lipschitz
# monitor (`lipschitz_monitor`, a trainer hook that logs its constants).
#
# Run from the repository root (code_path is read relative to where you start it):
#   python examples/lesr_trainer/train.py
#   python examples/lesr_trainer/train.py lesr.mode=baseline
#   python examples/lesr_trainer/train.py lesr.task=Swimmer-v5 lesr.code_path=examples/swimmer_pair.py
# TD3 defaults are the reference implementation's (Fujimoto et al., 2018,
# github.com/sfujim/TD3), the one the paper used.

defaults:
  - replay_buffer@replay_buffer: tensordict
  - storage@replay_buffer.storage: lazy_tensor
  - sampler@replay_buffer.sampler: random
  - writer@replay_buffer.writer: round_robin

  - trainer@trainer: td3
  - collector@collector: sync
  - env@training_env: lesr_env
  - network@models.policy_model: tensordict_sequential
  - network@networks.policy_network: mlp
  - network@networks.qvalue_network: mlp
  - network@policy_module1: tensordict_module
  - model@policy_module2: tanh_module
  - model@models.qvalue_model: value
  - exploration@exploration_module: additive_gaussian

  - loss@loss: td3
  - target_net_updater@target_net_updater: soft
  - optimizer@optimizer: adam
  - logger@logger: csv
  - hook@lipschitz: lipschitz_monitor
  - _self_

# The task and its pair of functions. The networks read the joint state: its size is
# the task's d plus the pair's n features (examples/hopper_pair.py: 11 + 4), and the
# critic reads it with the action; both sizes come from the task and the checked file.
lesr:
  task: Hopper-v5
  code_path: examples/hopper_pair.py
  mode: lesr
  joint_dim: ${lesr_policy_dim:${lesr.task},${lesr.code_path},${lesr.mode}}
  critic_dim: ${lesr_critic_dim:${lesr.task},${lesr.code_path},${lesr.mode}}
  action_dim: ${lesr_action_dim:${lesr.task}}
  policy_key: ${lesr_policy_key:${lesr.mode}}  # joint_state; source_state for no_state

# Networks: 256-256 ReLU (TD3 reference), reading the joint state s_c = (s, F(s)).
networks:
  policy_network:
    in_features: ${lesr.joint_dim}
    out_features: ${lesr.action_dim}
    num_cells: [256, 256]
    activation_class:
      _target_: torch.nn.ReLU
    device: cpu

  qvalue_network:
    in_features: ${lesr.critic_dim}
    out_features: 1
    num_cells: [256, 256]
    activation_class:
      _target_: torch.nn.ReLU
    device: cpu

policy_module1:
  module: ${networks.policy_network}
  in_keys: ["${lesr.policy_key}"]
  out_keys: ["param"]

policy_module2:
  in_keys: ["param"]
  out_keys: ["action"]
  low: -1
  high: 1

models:
  policy_model:
    modules:
      - ${policy_module1}
      - ${policy_module2}

  qvalue_model:
    network: ${networks.qvalue_network}
    in_keys: ["${lesr.policy_key}", "action"]
    out_keys: ["state_action_value"]

# Gaussian exploration noise of std 0.1 throughout (TD3 reference: expl_noise=0.1).
exploration_module:
  sigma_init: 1.0
  sigma_end: 1.0
  annealing_num_steps: 1000
  mean: 0.0
  std: 0.1
  action_key: action

# The LESR env: training reward r + w * r_i, extrinsic and intrinsic parts apart.
training_env:
  task: ${lesr.task}
  code_path: ${lesr.code_path}
  mode: ${lesr.mode}
  seed: ${trainer.seed}
  _partial_: true

# Per-dimension Lipschitz constants of the extrinsic reward, logged as lipschitz/...
lipschitz:
  task: ${lesr.task}

# TD3 loss: target policy noise 0.2 clipped at 0.5, L2 critic loss (TD3 reference).
loss:
  _partial_: true
  actor_network: null
  qvalue_network: null
  num_qvalue_nets: 2
  loss_function: l2
  delay_actor: true
  delay_qvalue: true
  policy_noise: 0.2
  noise_clip: 0.5

# Target networks: tau = 0.005 (TD3 reference), i.e. eps = 1 - tau.
target_net_updater:
  eps: 0.995
  tau: null

# Adam 3e-4 (TD3 reference).
optimizer:
  lr: 3.0e-4

# 1e6 steps (the paper's final budget), 25e3 random steps first (TD3 reference:
# start_timesteps), one update per environment step (optim_steps_per_batch below).
collector:
  create_env_fn: ${training_env}
  total_frames: 1_000_000
  frames_per_batch: 1000
  init_random_frames: 25_000
  device: cpu
  auto_register_policy_transforms: true  # what the policy needs (InitTracker) on the env
  _partial_: true

# Batch 256 from a 1e6-transition buffer (TD3 reference).
replay_buffer:
  batch_size: 256
  storage:
    max_size: 1_000_000
    device: cpu

# CSV files under the run's directory: <run dir>/csv/<exp_name>/scalars/<name>.csv.
logger:
  exp_name: lesr_td3_${lesr.task}
  log_dir: ${hydra:runtime.output_dir}/csv

trainer:
  collector: ${collector}
  optimizer: ${optimizer}
  logger: ${logger}
  total_frames: ${collector.total_frames}
  optim_steps_per_batch: ${collector.frames_per_batch}
  loss_module: ${loss}
  actor_network: ${models.policy_model}
  qvalue_network: ${models.qvalue_model}
  exploration_module: ${exploration_module}
  target_net_updater: ${target_net_updater}
  value_estimator_gamma: 0.99  # discount (TD3 reference)
  seed: 0
  clip_grad_norm: true
  clip_norm: null
  replay_buffer: ${replay_buffer}
  save_trainer_file: null
  async_collection: false
  policy_update_delay: 2  # actor and targets every 2 critic updates (TD3 reference)
  log_interval: 0  # log after every batch
  hooks:
    - ${lipschitz}
