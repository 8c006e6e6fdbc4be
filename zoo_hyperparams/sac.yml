# SB3's SAC + HER on the ten surgical tasks, with the DEX reference's SAC settings: 3x256 nets, batch 128, lr 1e-4
# (actor, critics and temperature), learnable temperature starting at 0.1 with target entropy -dim(A) (SB3's "auto"),
# tau 0.005, gamma 0.99, 1000 random warm-up steps, 40 gradient steps per 50 env steps, HER "future" with 4
# relabelled goals, a 1e5-transition buffer, 100k steps. Exploration comes from the stochastic policy (no added noise).
#
# Observation normalisation: the reference normalises observations and goals (running mean/std, clip 5); SB3's SAC
# does not, so every entry wraps the env in VecNormalize with the same clip, observations only
# (norm_reward=False: the sparse {-1, 0} rewards stay raw, as in the reference). VecNormalize keeps separate statistics
# per key and updates them from env steps (the reference also feeds relabelled goals); enjoy and record_video reload
# the saved statistics. A difference that remains: no action penalty mean(a^2) in the actor loss.
#
#   python -m rl_zoo3.train --algo sac --env NeedlePick-v0 --conf-file zoo_hyperparams/sac.yml
#   (installed package: --conf-file "$(python -m sb3_dex.zoo hyperparams sac)")

ECMReach-v0: &goal-task
  n_timesteps: !!float 1e5
  policy: MultiInputPolicy
  learning_rate: !!float 1e-4
  buffer_size: 100000
  batch_size: 128
  learning_starts: 1000
  train_freq: 50
  gradient_steps: 40
  tau: 0.005
  gamma: 0.99
  ent_coef: auto_0.1
  policy_kwargs: "dict(net_arch=[256, 256, 256])"
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(n_sampled_goal=4, goal_selection_strategy='future')"
  normalize: "dict(norm_obs=True, norm_reward=False, clip_obs=5.0)"
  monitor_kwargs: "dict(info_keywords=('is_success',))"

MisOrient-v0:
  <<: *goal-task

StaticTrack-v0:
  <<: *goal-task

NeedleReach-v0:
  <<: *goal-task

GauzeRetrieve-v0:
  <<: *goal-task

NeedlePick-v0:
  <<: *goal-task

PegTransfer-v0:
  <<: *goal-task

NeedleRegrasp-v0:
  <<: *goal-task

BiPegTransfer-v0:
  <<: *goal-task

# Plain Box observations, dense reward, 500-step episodes: no HER, no success flag.
ActiveTrack-v0:
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  learning_rate: !!float 1e-4
  buffer_size: 100000
  batch_size: 128
  learning_starts: 1000
  train_freq: 50
  gradient_steps: 40
  tau: 0.005
  gamma: 0.99
  ent_coef: auto_0.1
  policy_kwargs: "dict(net_arch=[256, 256, 256])"
  normalize: "dict(norm_obs=True, norm_reward=False, clip_obs=5.0)"
