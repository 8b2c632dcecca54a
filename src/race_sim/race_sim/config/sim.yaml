# Defaults of nnod-sim (race_sim/sim_node.py). The node loads this file first, so any
# --params-file or -p given on the command line overrides it. Times are sim time unless
# marked "wall".
/**:
  ros__parameters:
    use_sim_time: false        # the sim owns /clock; it never follows it
    track: default             # "default" | "thunderhill" | TUMFTM name | CSV path
    cars: [ego, rival]         # car 0 is the ego; each car listens on /<car>/control
    sim_hz: 10                 # integration rate (Hz), a multiple of the 10 Hz control rate
    lockstep: false            # true: wait for every active agent's control each control tick
    rate_factor: 1.0           # real-time mode: sim seconds per wall second (<= 0: flat out)
    control_timeout: 0.5       # s: a car whose latest control is older brakes (stale_control)
    startup_timeout: 120.0     # wall s to wait for every agent's first control (compiling)
    lockstep_timeout: 5.0      # wall s per control tick before a silent agent counts as stale
    republish_period: 0.5      # wall s: re-send the current state while waiting for controls
    seed: 0                    # >= 0: runner.random_start(PRNGKey(seed)); < 0: the grid below
    # initial_state: [...]     # optional N*4 floats (x, y, psi, v per car): overrides seed/grid
    grid:
      s_ego: 0.0               # m, ego's arc length
      gap: 12.0                # m between consecutive cars (rivals ahead)
      offset: 0.0              # m lateral offset of every car (left +)
      speed: 15.0              # m/s
    respawn_rival_ahead: false # endurance: respawn a rival once the ego leads it by respawn_pass
    respawn_pass: 10.0         # m
    respawn_gap: 30.0          # m ahead of the ego
    respawn_speed: -1.0        # m/s of the respawned rival; < 0: keep its speed
    duration: 0.0              # s; 0 = run until stopped
    summary_file: ""           # optional path: the final summary as JSON
    diagnostics_period: 1.0    # s between /diagnostics messages
    float32: false             # default float64
