# ProDEX (sb3-dex's own method, docs/prodex.md) on the ten surgical tasks: DEX's settings (100k steps, 100
# demonstrations from each task's scripted expert, HER "future" with 4 relabelled goals, a 1e5-transition buffer)
# plus its additions, written out (they are the class's defaults): a BC network as the expert estimate
# (expert_estimator), the average of its weights (bc_kwargs ema), from which the actor starts (bc_init); an actor
# regressed onto the stored actions the critics value above its own (advantage_temperature 0.1, no action penalty)
# plus DEX's guidance alpha 5, without TD3+BC's scale (scale_alpha) or a Q-filter (q_filter); exploration around the
# critics' choice between the actor's action and the estimate (propose), the same choice in the critic target
# (bootstrap_proposal), clipped on sparse rewards to [-1/(1-gamma), 0] (target_clip auto); twin critics (the class's
# default) and half of every replay batch from the demos (demo_ratio=0.5); deployed as the critics' choice between the
# average of the actor's weights (averaged_actor) and the estimate (deploy_proposal).
#
#   python -m rl_zoo3.train --algo prodex --env BiPegTransfer-v0            (this file is the default for --algo prodex)

ECMReach-v0: &goal-task
  n_timesteps: !!float 1e5
  policy: MultiInputPolicy
  n_demos: 100
  alpha: 5.0
  k: 5
  propose: true
  bootstrap_proposal: true
  q_filter: false
  scale_alpha: false
  advantage_temperature: 0.1
  action_l2: 0.0
  target_clip: auto
  expert_estimator: bc
  bc_kwargs: {ema: 0.01}
  bc_init: true
  actor_warmup: 0
  averaged_actor: true
  deploy_proposal: true
  buffer_size: 100000
  replay_buffer_class: DemoHerReplayBuffer
  replay_buffer_kwargs: "dict(n_sampled_goal=4, goal_selection_strategy='future', demo_ratio=0.5)"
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

# A plain Box observation with a dense reward and 500-step episodes: no goals to relabel and no success flag.
ActiveTrack-v0:
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  n_demos: 100
  alpha: 5.0
  k: 5
  propose: true
  bootstrap_proposal: true
  q_filter: false
  scale_alpha: false
  advantage_temperature: 0.1
  action_l2: 0.0
  target_clip: auto
  expert_estimator: bc
  bc_kwargs: {ema: 0.01}
  bc_init: true
  actor_warmup: 0
  averaged_actor: true
  deploy_proposal: true
  buffer_size: 100000
  replay_buffer_class: DemoReplayBuffer
