# Parameters of the bag_recorder node (latent_policy_commander.recorder_node): every parameter it
# declares, with its default (key /**/bag_recorder: any namespace).  ro: read-only; live:
# applied at run time.
/**/bag_recorder:
  ros__parameters:
    bag_path: bags/graph         # ro: bag folder to create (MCAP splits)
    topics: ['']                 # ro: topics to record (['']: every topic in its namespace)
    split_seconds: 2.0           # live: close a split (a complete MCAP file) this often (s)
