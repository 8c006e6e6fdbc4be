# ProDEX (sb3-dex's own method, docs/prodex.md) on the ten surgical tasks: DEX's settings (100k steps, 100
# demonstrations from each task's scripted expert, HER "future" with 4 relabelled goals, a 1e5-transition buffer)
# plus its additions, written out: a BC network as the expert estimate (expert_estimator), from which the actor
# starts (bc_init), trained from its first update (actor_warmup 0); a guidance weight alpha times the critic's scale
# (alpha 5, scale_alpha), without a Q-filter (q_filter);
# exploration around the critic's choice between the actor's action and the estimate (propose), the same choice in
# the critic target (bootstrap_proposal), twin critics (the class's default) and half of every replay batch from the
# demos (demo_ratio=0.5).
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
  scale_alpha: true
  expert_estimator: bc
  bc_init: true
  actor_warmup: 0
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
  scale_alpha: true
  expert_estimator: bc
  bc_init: true
  actor_warmup: 0
  buffer_size: 100000
  replay_buffer_class: DemoReplayBuffer
