"""The graph's contract: every topic, service and action name, the QoS of every stream, and the
name rule of a policy run, in one place (docs/design.md "Graph").

ROS-free (plain data): the nodes turn a :class:`QoS` into an rclpy profile with
``latent_policy_common.node_runtime.qos_profile``; the campaign, the commander, the recorder and
the tests read the names from here.  Names are relative (a campaign namespaces whole graphs),
except ``/diagnostics``.  A publisher and every subscriber of one topic use its one :class:`QoS`.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class QoS:
    """A stream's QoS: KEEP_LAST ``depth``, RELIABLE (every stream of the graph is recorded to
    bags, which must hold every message), TRANSIENT_LOCAL when ``latched`` (a late subscriber
    gets the last ``depth`` messages)."""

    depth: int
    latched: bool = False


@dataclass(frozen=True)
class Topic:
    """A topic of the graph: its (relative) name, message type and QoS."""

    name: str
    type: str
    qos: QoS


# --- QoS profiles ---------------------------------------------------------------------------
LATEST = QoS(depth=1, latched=True)  # "the model being served": the last one to late joiners
STREAM = QoS(depth=10)               # images, outcomes, trajectories, diagnostics
# A motion is a burst of 80 joint states (79 steps + the start) that a bag must hold completely.
MOTION = QoS(depth=200)
# Sample records of one evaluation batch: large messages published back to back.
SAMPLES = QoS(depth=1000)
# A whole EM iteration's episodes are published in one burst (and read by the commander and the
# recorder): deep enough for the largest batch the trainer allows.
EPISODES_QOS = QoS(depth=5000)
RECORDER_DEPTH = 1000  # the recorder's queue for a topic the contract does not name

# --- topics ---------------------------------------------------------------------------------
JOINT_STATES = Topic('joint_states', 'sensor_msgs/msg/JointState', MOTION)
CAMERA_IMAGE = Topic('camera/image_raw', 'sensor_msgs/msg/Image', STREAM)
CAMERA_INFO = Topic('camera/camera_info', 'sensor_msgs/msg/CameraInfo', STREAM)
SCENE_OUTCOME = Topic('scene_outcome', 'latent_policy_msgs/msg/SceneOutcome', STREAM)
CONTROLLER_TRAJECTORY = Topic('right_arm_controller/joint_trajectory',
                              'trajectory_msgs/msg/JointTrajectory', STREAM)
MODEL_INFO = Topic('model_info', 'latent_policy_msgs/msg/ModelInfo', LATEST)
TRAJECTORY = Topic('trajectory', 'trajectory_msgs/msg/JointTrajectory', STREAM)
LATENT_ACTION = Topic('latent_action', 'std_msgs/msg/Float32MultiArray', STREAM)
EPISODES = Topic('episodes', 'latent_policy_msgs/msg/Episode', EPISODES_QOS)
EVALUATION_SAMPLES = Topic('evaluation_samples', 'latent_policy_msgs/msg/EvaluationSamples',
                           SAMPLES)
METRICS = Topic('metrics', 'latent_policy_msgs/msg/ModelMetrics', SAMPLES)
DIAGNOSTICS = Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', STREAM)
TOPICS = (JOINT_STATES, CAMERA_IMAGE, CAMERA_INFO, SCENE_OUTCOME, CONTROLLER_TRAJECTORY,
          MODEL_INFO, TRAJECTORY, LATENT_ACTION, EPISODES, EVALUATION_SAMPLES, METRICS,
          DIAGNOSTICS)

# --- services (name: type) ------------------------------------------------------------------
RESET_SCENE = 'reset_scene'                      # yumi_sim, latent_policy_msgs/srv/ResetScene
RESET_SCENES = 'reset_scenes'                    # yumi_sim, ResetScenes
EXECUTE_TRAJECTORIES = 'execute_trajectories'    # yumi_sim, ExecuteTrajectories
PUBLISH_CAMERA = 'publish_camera'                # yumi_sim, std_srvs/srv/Trigger
SELECT_MODEL = 'select_model'                    # trajectory_generator, SelectModel
GENERATE_TRAJECTORIES = 'generate_trajectories'  # trajectory_generator, GenerateTrajectories
RECORDER_FLUSH = '~/flush'                       # bag_recorder, std_srvs/srv/Trigger
# The lifecycle_manager (latent_policy_lifecycle): its node name in every graph that has one,
# and its services.
LIFECYCLE_MANAGER = 'lifecycle_manager'
MANAGE_NODES = '~/manage_nodes'  # ManageLifecycleNodes: STARTUP, PAUSE, RESUME, RESET, SHUTDOWN
IS_ACTIVE = '~/is_active'        # std_srvs/srv/Trigger: every managed node active and heard
SERVICES = {RESET_SCENE: 'latent_policy_msgs/srv/ResetScene',
            RESET_SCENES: 'latent_policy_msgs/srv/ResetScenes',
            EXECUTE_TRAJECTORIES: 'latent_policy_msgs/srv/ExecuteTrajectories',
            PUBLISH_CAMERA: 'std_srvs/srv/Trigger',
            SELECT_MODEL: 'latent_policy_msgs/srv/SelectModel',
            GENERATE_TRAJECTORIES: 'latent_policy_msgs/srv/GenerateTrajectories',
            RECORDER_FLUSH: 'std_srvs/srv/Trigger',
            MANAGE_NODES: 'latent_policy_msgs/srv/ManageLifecycleNodes',
            IS_ACTIVE: 'std_srvs/srv/Trigger'}


def private(node: str, name: str) -> str:
    """A node's private service (``~/<x>``) as another node of its namespace names it
    (``node`` may be a full name: '/deploy/lifecycle_manager')."""
    return f'{node}/{name.removeprefix("~/")}'


def change_state(node: str) -> str:
    """A managed node's lifecycle_msgs/srv/ChangeState service."""
    return f'{node}/change_state'


def get_state(node: str) -> str:
    """A managed node's lifecycle_msgs/srv/GetState service."""
    return f'{node}/get_state'


# --- actions (name: type) -------------------------------------------------------------------
TRAIN_POLICY = 'train_policy'      # em_trainer
EVALUATE_MODEL = 'evaluate_model'  # evaluator
PICK = 'pick'                      # visuomotor_policy
ACTIONS = {TRAIN_POLICY: 'latent_policy_msgs/action/TrainPolicy',
           EVALUATE_MODEL: 'latent_policy_msgs/action/EvaluateModel',
           PICK: 'latent_policy_msgs/action/PickObject'}


def topic(name: str) -> Topic | None:
    """The contract's topic of ``name``, relative or resolved in any namespace
    ('/c/job/episodes' is EPISODES); None for a topic the contract does not name."""
    for t in TOPICS:
        if name == t.name or (not t.name.startswith('/') and name.endswith('/' + t.name)):
            return t
    return None


# --- policy runs ----------------------------------------------------------------------------
# TrainPolicy's em_config values (all of them: em_trainer.em.EM_CONFIGS, em_config_overrides;
# a baseline kind 'rbf<K>' is one too): '' or 'tuned' is the tuned EMConfig defaults, 'fast' a
# smaller pi_theta input and fewer M-step epochs, 'paper' eqs. (5)/(6) as written.
EM_CONFIG_TUNED = 'tuned'
EM_CONFIG_FAST = 'fast'
EM_CONFIG_PAPER = 'paper'
# The configuration an empty em_config names (docs/performance.md, "EM iterations").
EM_CONFIG_DEFAULT = EM_CONFIG_TUNED
BASELINE_RUN = 'baseline'  # the run name of the trajectory-space baseline (it has no model)


def run_name(model_id: str, em_config: str = '') -> str:
    """The name of a policy run (its folder policies/<run name>/<seed>/ and the first part of
    its episodes' run_id): the model id ('baseline' for the baseline), and for an EM
    configuration other than the default '_<em_config>_em' ('VAE5_paper_em')."""
    suffix = f'_{em_config}_em' if em_config not in ('', EM_CONFIG_DEFAULT) else ''
    return f'{model_id or BASELINE_RUN}{suffix}'


def run_id(model_id: str, em_config: str, seed: int) -> str:
    """'<run name>/<seed>': the run_id of every Episode of the run (and its campaign item)."""
    return f'{run_name(model_id, em_config)}/{int(seed)}'
