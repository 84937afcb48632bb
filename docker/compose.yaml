# The graph's nodes as separate services of one image, host networking, one campaign namespace.
# The node services are generated from the node table: python -m latent_policy_bringup.compose
# docker/compose.yaml (tests/test_docker_consistency.py checks them).
# Artifacts (data set, models, bags) live in the shared ./runs volume.
x-node: &node
  image: latent-policy:jazzy
  build:
    context: ..
    dockerfile: docker/Dockerfile
  network_mode: host
  ipc: host   # FastDDS shared-memory transport between the containers
  environment:
    ROS_AUTOMATIC_DISCOVERY_RANGE: SYSTEM_DEFAULT  # with the image's loopback-only FastDDS profile
    ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-0}"
  volumes:
    - ../runs:/opt/latent_policy/runs

services:
  # The graph's nodes (latent_policy_bringup.graphs.NODES) in namespace /lp; the deploy
  # profile's visuomotor_policy serves a bundle made by `export_policy` with the bundle's
  # generator in-process (docs/deployment.md).
  # --- BEGIN node services (python -m latent_policy_bringup.compose; do not edit) ---
  yumi_sim:  # yumi_sim_bridge/yumi_sim, config/yumi_sim.yaml
    <<: *node
    command: ["ros2", "run", "yumi_sim_bridge", "yumi_sim", "--ros-args", "-r", "__ns:=/lp",
              "--params-file",
              "/opt/latent_policy/ros2_ws/install/latent_policy_bringup/share/latent_policy_bringup/config/yumi_sim.yaml"]
  trajectory_generator:  # generative_models/trajectory_generator, config/trajectory_generator.yaml
    <<: *node
    command: ["ros2", "run", "generative_models", "trajectory_generator", "--ros-args", "-r",
              "__ns:=/lp", "--params-file",
              "/opt/latent_policy/ros2_ws/install/latent_policy_bringup/share/latent_policy_bringup/config/trajectory_generator.yaml",
              "-p", "models_dir:=/opt/latent_policy/runs/quick/models"]
  evaluator:  # evaluator/evaluator, config/evaluator.yaml
    <<: *node
    command: ["ros2", "run", "evaluator", "evaluator", "--ros-args", "-r", "__ns:=/lp",
              "--params-file",
              "/opt/latent_policy/ros2_ws/install/latent_policy_bringup/share/latent_policy_bringup/config/evaluator.yaml"]
  em_trainer:  # em_trainer/em_trainer, config/em_trainer.yaml
    <<: *node
    command: ["ros2", "run", "em_trainer", "em_trainer", "--ros-args", "-r", "__ns:=/lp",
              "--params-file",
              "/opt/latent_policy/ros2_ws/install/latent_policy_bringup/share/latent_policy_bringup/config/em_trainer.yaml"]
  visuomotor_policy:  # latent_deploy/visuomotor_policy, config/visuomotor_policy.yaml
    <<: *node
    command: ["ros2", "run", "latent_deploy", "visuomotor_policy", "--ros-args", "-r", "__ns:=/lp",
              "--params-file",
              "/opt/latent_policy/ros2_ws/install/latent_policy_bringup/share/latent_policy_bringup/config/visuomotor_policy.yaml",
              "-p", "bundle:=/opt/latent_policy/runs/deploy/bundle", "-p", "generator:=bundle"]
    profiles: ["deploy"]
  bag_recorder:  # latent_policy_commander/bag_recorder, config/bag_recorder.yaml
    <<: *node
    command: ["ros2", "run", "latent_policy_commander", "bag_recorder", "--ros-args", "-r",
              "__ns:=/lp", "--params-file",
              "/opt/latent_policy/ros2_ws/install/latent_policy_bringup/share/latent_policy_bringup/config/bag_recorder.yaml",
              "-p", "bag_path:=/opt/latent_policy/runs/docker/bags/graph"]
  lifecycle_manager:  # latent_policy_lifecycle/lifecycle_manager, config/lifecycle_manager.yaml
    <<: *node
    command: ["ros2", "run", "latent_policy_lifecycle", "lifecycle_manager", "--ros-args", "-r",
              "__ns:=/lp", "--params-file",
              "/opt/latent_policy/ros2_ws/install/latent_policy_bringup/share/latent_policy_bringup/config/lifecycle_manager.yaml",
              "-p", "node_names:=[yumi_sim,trajectory_generator,evaluator,em_trainer]"]
  # --- END node services ---
  # The campaign's jobs on a Dask cluster: one scheduler and N workers on loopback
  # (host networking, one machine; on several machines give --host the machine's address and
  # share ./runs).  Each job starts its own nodes in its worker's container with a domain id of
  # its own: the domain-id locks live in a volume every worker shares (lp-domains).
  #   docker compose -f docker/compose.yaml --profile cluster up --scale dask_worker=4
  #   docker compose -f docker/compose.yaml run --rm campaign
  dask_scheduler:
    <<: *node
    command: ["dask", "scheduler", "--host", "127.0.0.1", "--port", "8786", "--no-dashboard",
              "--dashboard-address", "127.0.0.1:0"]
    profiles: ["cluster"]
  dask_worker:
    <<: *node
    command: ["dask", "worker", "tcp://127.0.0.1:8786", "--host", "127.0.0.1", "--nthreads",
              "1", "--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--memory-limit", "0"]
    volumes:
      - ../runs:/opt/latent_policy/runs
      - lp-domains:/tmp/lp-ros-domains
    depends_on: [dask_scheduler]
    profiles: ["cluster"]
  campaign:
    <<: *node
    command: ["ros2", "run", "latent_campaign", "campaign", "--profile", "quick", "--output",
              "/opt/latent_policy/runs/quick", "--scheduler", "tcp://127.0.0.1:8786"]
    depends_on: [dask_worker]
    profiles: ["cluster"]
  # One-shot: the whole deployed graph with its trials (it starts its own node processes).
  deploy:
    <<: *node
    command: ["ros2", "run", "latent_deploy", "deploy", "--policy",
              "/opt/latent_policy/runs/quick/policies/VAE5/0", "--trials", "50", "--output",
              "/opt/latent_policy/runs/docker/deploy"]
    profiles: ["deploy"]

volumes:
  lp-domains:
