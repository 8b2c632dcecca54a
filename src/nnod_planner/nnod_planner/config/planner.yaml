# Defaults of nnod-planner (nnod_planner/planner_node.py). The node loads this file first, so
# any --params-file or -p given on the command line overrides it.
/**:
  ros__parameters:
    use_sim_time: true         # the sim owns /clock
    agent: ego                 # this planner's car (one of cars)
    cars: [ego, rival]         # all cars, car 0 = the ego; the game is N = len(cars) players
    policy: game               # game | neural_nod | mlp_ig | e2e_bc | replay | idle
    track: default
    horizon: 21                # plan steps T of the game
    plan_dt: 0.2               # s per plan step, in [0.1, 1]: 0.1 is the control period; longer looks
    #                          # further ahead at the same solve cost (warm starts shift by 0.1 / plan_dt)
    contact_guard: 1.0         # s: > 0 checks that much of each plan for contact with a car ahead and then
    #                          # caps the acceleration (planner_step.planned_contact; /diagnostics guards.*);
    #                          # 0: off (nnod-race's rivals, as nnod-eval's)
    max_iter: 15               # ILQ iterations per solve
    tol: 0.005                 # relative change of the summed cost that ends a solve
    stall_stop: 0              # > 0: a solve also ends, not converged, after this many consecutive short
    #                          # line-search steps that raised the summed cost (ilq_game.solve_game); 0: off
    block_weight: 30.0         # game: the rivals' block weight theta_bl (in this agent's game)
    # weights: [...]           # game: override theta, N*K values (row-major [N, K]) or one
    #                          # per option label (costs.option_labels order)
    checkpoint: ""             # neural_nod / mlp_ig / e2e_bc: nnod-train output folder;
    #                          # "" = shipped nnod_planner/models/<policy>; neural_nod: "prior" =
    #                          # no network, the NOD parameters below
    nod:                       # neural_nod with checkpoint "prior": NOD parameters, held
      d: 1.0                   # constant over the horizon (scalars broadcast to every slot)
      b: 0.0
      alpha: 1.0
      gamma: 0.0
      beta: 0.0
      delta: 0.0
      lam: 1.0
      method: euler            # euler | rk4
      break_indecision: true   # nod.break_indecision on the parameters (Theorem 1 guard)
    bag: ""                    # replay: MCAP bag with /race/state
    replay_car: ""             # replay: whose recorded trajectory to follow ("" = agent)
    replay_lookahead: 0.6      # s, pure-pursuit look-ahead along the recording
    lockstep: false            # true: no deadline (the sim waits for this planner)
    deadline_ms: 100.0         # real time: a slower cycle publishes the minimal-risk control
    diverge_margin: 2.0        # m: an unconverged plan this far beyond the track edge = diverged
    float32: false             # default float64
    cost:                      # costs.CostParams (tests/test_config.py keeps these equal to the code)
      contour: 10.0            # weight on (e - e_race)^2 (1/m^2)
      speed: 2.0               # weight on (v - v_scale v_ref)^2 (s^2/m^2), v_ref the track's feasible speed
      v_scale: 0.7             # reference-speed scale, a scalar or one per car (1)
      progress: 1.0            # weight on -(s - s0) (1/m)
      accel: 1.0               # weight on a^2 (s^4/m^2)
      steer: 1.0               # weight on delta^2 (1/rad^2)
      edge: 1000.0             # weight on hinge(|e| beyond the edge minus the margin)^2 (1/m^2)
      edge_margin: 1.0         # m kept between the car's centre line and an edge
      alat: 500.0              # weight on hinge(|a_lat| - (a_lat_max - alat_margin))^2 (s^4/m^2)
      alat_margin: 0.5         # m/s^2
      speed_limit: 10.0        # weight on hinge(v - v_max)^2 and hinge(v_min - v)^2 (s^2/m^2)
      prox: 2000.0             # ego's collision penalty on hinge(d_safe - d)^2 (1/m^2)
      prox_radius: 1.6         # m, two circles per car at +-prox_offset along the heading
      prox_offset: 1.25        # m
      prox_margin: 0.6         # m
      lane: 20.0               # scale of the inside / outside terms (1/m^2)
      overtake_cap: 20.0       # m
      follow_gap: 10.0         # m between centres (5 m cars: a 5 m bumper gap)
      alat_dev: 0.0            # weight on (a_lat - v^2 kappa_race)^2 (s^4/m^2); 1: ~5x faster solves, fewer passes (costs.py)
