# Parameters of the lifecycle_manager node (latent_policy_lifecycle.manager_node): every parameter
# it declares, with its default (key /**/lifecycle_manager: any namespace).  ro: read-only.
# node_names has no default in the node (it refuses to start without one): each graph of
# latent_policy_bringup.graphs gives its managed nodes; the value here is the simulation graph's.
/**/lifecycle_manager:
  ros__parameters:
    node_names: [yumi_sim]       # ro: managed nodes in start-up order (relative to its namespace)
    autostart: true              # ro: STARTUP when the manager runs (false: wait for ~/manage_nodes)
    heartbeat_timeout: 4.0       # ro: s without a /diagnostics status before a node is reported dead (0: off)
    service_timeout: 120.0       # ro: s to wait for a node's lifecycle services
    transition_timeout: 120.0    # ro: s one transition may take
    diagnostics_rate: 1.0        # ro: Hz of its /diagnostics status (0: none)
    hardware_id: lifecycle_manager  # ro: hardware_id of its diagnostic statuses (default: the node name)
