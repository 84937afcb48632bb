# Parameters of the evaluator node (evaluator.evaluator_node): every parameter it declares, with
# its default (key /**/evaluator: any namespace).  ro: read-only; live: applied at run time.
/**/evaluator:
  ros__parameters:
    # managed node (latent_policy_common.managed)
    autostart: true              # ro: configure and activate at start-up (false: wait for ~/change_state)
    hardware_id: evaluator       # ro: hardware_id of its diagnostic status (default: the node name)
    diagnostics_rate: 1.0        # ro: Hz of /diagnostics (0: none)
    batch_size: 1000             # live: trajectories per generate/execute request
    peer_timeout: 120.0          # live: seconds to wait for the generator or simulator
    results_dir: ''              # ro: default folder for result JSON files ("" = the goal decides)
    results_root: ''             # ro: folder every result must lie in ("" = not confined)
    overwrite_results: false     # ro: replace an existing <model>.json result
    # limits of one EvaluateModel goal (docs/nodes.md "Limits")
    max_interventions: 100       # ro: most interventions D per latent dim
    max_samples_per_intervention: 400  # ro: most samples n per intervention (kernel memory ~ n^2)
    max_resamples: 1000          # ro: most resampled training sets p
    max_permutations: 1000       # ro: most permutations per MMD test
    max_l3_anchors: 10000        # ro: most L3 anchors
    max_l3_points: 20000         # ro: most points per L3 neighbourhood
    max_pr_samples: 100000       # ro: most precision/recall samples
    max_pr_k: 100                # ro: largest precision/recall k
    max_permutation_work: 64640000  # ro: most (2n)^2 (permutations + 1) per MMD test (4 x 400^2 x 101)
    max_trajectories: 200000     # ro: most trajectories sampled by one goal
