# The graph's nodes as separate services of one image, host networking, one campaign namespace.
# Artifacts (data set, models, bags) live in the shared ./runs volume.
x-node: &node
  image: latent-policy:jazzy
  build:
    context: ..
    dockerfile: docker/Dockerfile
  network_mode: host
  ipc: host   # FastDDS shared-memory transport between the containers
  environment:
    ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST
    ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-0}"
  volumes:
    - ../runs:/opt/latent_policy/runs

services:
  yumi_sim:
    <<: *node
    command: ["ros2", "run", "yumi_sim_bridge", "yumi_sim", "--ros-args", "-r", "__ns:=/lp"]
  trajectory_generator:
    <<: *node
    command: ["ros2", "run", "generative_models", "trajectory_generator", "--ros-args",
              "-r", "__ns:=/lp", "-p", "models_dir:=/opt/latent_policy/runs/quick/models"]
  evaluator:
    <<: *node
    command: ["ros2", "run", "evaluator", "evaluator", "--ros-args", "-r", "__ns:=/lp"]
  em_trainer:
    <<: *node
    command: ["ros2", "run", "em_trainer", "em_trainer", "--ros-args", "-r", "__ns:=/lp"]
  bag_recorder:
    <<: *node
    command: ["ros2", "run", "latent_campaign", "bag_recorder", "--ros-args", "-r", "__ns:=/lp",
              "-p", "bag_path:=/opt/latent_policy/runs/docker/bags/graph"]
  # The deployed policy (issue 11) as a managed node on the controller topic, with the bundle's
  # generator in-process; a bundle comes from `export_policy` (README "Deploying a trained policy").
  visuomotor_policy:
    <<: *node
    command: ["ros2", "run", "latent_deploy", "visuomotor_policy", "--ros-args", "-r", "__ns:=/lp",
              "-p", "bundle:=/opt/latent_policy/runs/deploy/bundle", "-p", "generator:=bundle"]
    profiles: ["deploy"]
  # One-shot: the whole deployed graph with its trials (it starts its own node processes).
  deploy:
    <<: *node
    command: ["ros2", "run", "latent_deploy", "deploy", "--policy",
              "/opt/latent_policy/runs/quick/policies/VAE5/0", "--trials", "50", "--output",
              "/opt/latent_policy/runs/docker/deploy"]
    profiles: ["deploy"]
