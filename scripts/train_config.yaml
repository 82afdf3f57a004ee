# Hyperparameters of scripts/train.py, keyed by role and algorithm.
#
# Each role/algorithm block holds the keyword arguments of the SB3 algorithm
# (PPO or SAC). `policy_kwargs.activation_fn` is a name ("tanh", "relu", "elu").
# The optional `train` block of a role holds training settings that the command
# line can override (attackers per training episode, evaluation schedule, env
# options such as radial_until_sensed).
#
# Observations already lie in [-1, 1] and rewards are +-1 per capture, so no
# VecNormalize is used: a saved model.zip is all a policy needs.

defender:
  train:
    train_attackers: 10        # engagements per training episode (evaluation: the paper's 200)
  ppo:
    learning_rate: 3.0e-4
    n_steps: 512               # per env; x n_envs = rollout size
    batch_size: 1024
    n_epochs: 10
    gamma: 0.995               # an engagement lasts ~240 steps (dt = 0.05)
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    policy_kwargs:
      net_arch: {pi: [64, 64], vf: [64, 64]}
      activation_fn: tanh
  sac:
    learning_rate: 3.0e-4
    buffer_size: 300000
    learning_starts: 10000
    batch_size: 256
    tau: 0.005
    gamma: 0.995
    train_freq: 1
    gradient_steps: 1
    policy_kwargs:
      net_arch: [64, 64]

attacker:
  train:
    train_attackers: 10
  ppo:
    learning_rate: 3.0e-4
    n_steps: 512
    batch_size: 1024
    n_epochs: 10
    gamma: 0.995
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    policy_kwargs:
      net_arch: {pi: [64, 64], vf: [64, 64]}
      activation_fn: tanh
  sac:
    learning_rate: 3.0e-4
    buffer_size: 300000
    learning_starts: 10000
    batch_size: 256
    tau: 0.005
    gamma: 0.995
    train_freq: 1
    gradient_steps: 1
    policy_kwargs:
      net_arch: [64, 64]
