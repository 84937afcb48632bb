"""Helpers for graph tests (imported by conftest.py and by bench scripts)."""
from __future__ import annotations

from collections.abc import Callable
import json
import os
from pathlib import Path
import re
import shutil
import time

from latent_policy_commander import processes

# Re-exported for the tests and bench scripts.
NodeProcess = processes.NodeProcess
clean_fastdds_shm = processes.clean_fastdds_shm
executable_path = processes.executable_path

ROOT = Path(__file__).resolve().parents[1]


_CLAIMS: list = []  # claims held for the life of this process (module-scoped graphs)


def claim_domain_for_test(index: int):
    """A domain id no concurrent graph on this host uses (latent_policy_common.domains: an
    flock per id, so two pytest processes, or a test beside a campaign, never share one);
    ``.domain_id``, ``.release()``."""
    from latent_policy_common.domains import claim_domain_id
    return claim_domain_id(1 + (os.getpid() * 7 + index) % 100)


def built_once(tmp_path_factory, name: str,
               build: Callable[[Path], object]) -> tuple[Path, object]:
    """``(folder, value)`` of a session-wide artefact that ``build(folder)`` makes (returning a
    JSON value): built once per pytest run.  Under pytest-xdist every worker is a process of its
    own with its own session fixtures; the first worker that needs the artefact builds it under
    the workers' shared base folder while holding a file lock, the others wait on the lock and
    use it (the pytest-xdist docs' "session-scoped fixture once" recipe).  Users only read it."""
    if os.environ.get('PYTEST_XDIST_WORKER') is None:
        folder = tmp_path_factory.mktemp(name)
        return folder, build(folder)
    from filelock import FileLock
    root = tmp_path_factory.getbasetemp().parent  # shared by the workers of this run
    folder, done = root / f'shared-{name}', root / f'shared-{name}.json'
    with FileLock(str(root / f'shared-{name}.lock')):
        if not done.is_file():
            shutil.rmtree(folder, ignore_errors=True)  # a build that failed in another worker
            folder.mkdir()
            done.write_text(json.dumps({'value': build(folder)}))
    return folder, json.loads(done.read_text())['value']


def campaign_results(folder: Path) -> dict:
    """Every number a campaign keeps, as JSON values: metrics, learning curves (run.json; not
    the faithful-EM runs, whose curves were seen to differ between two runs) and the models'
    final losses and weight hashes.  Compared bit for bit only with a campaign made on the
    same machine and library build (the ``reference_tiny`` fixture): training in float32
    amplifies the last-bit differences of another CPU's kernels (README "Reproducibility")."""
    out = {}
    for f in sorted((folder / 'metrics').glob('*.json')):
        if f.name != 'analysis.json':
            out[f'metrics/{f.stem}'] = json.loads(f.read_text())['measures']
    for f in sorted((folder / 'policies').glob('*/*/run.json')):
        name = f.parent.parent.name  # a faithful-EM run: '<model>_<em_config>_em'
        if not (name.endswith('_em') and not name.startswith('baseline')):
            out[str(f.relative_to(folder))] = json.loads(f.read_text())
    for f in sorted((folder / 'models').glob('*/spec.json')):
        spec = json.loads(f.read_text())
        out[str(f.relative_to(folder))] = [spec['final_losses'], spec.get('weights_sha256')]
    return json.loads(json.dumps(out))


def write_run_json(folder: Path, name: str, seed: int, curve: list[float],
                   batch: int = 10) -> None:
    """policies/<name>/<seed>/run.json of a policy run with the learning curve ``curve`` (one
    mean reward per iteration of ``batch`` episodes), as the campaign's policy job writes it."""
    d = folder / 'policies' / name / str(seed)
    d.mkdir(parents=True)
    (d / 'run.json').write_text(json.dumps({
        'model_id': name, 'seed': seed, 'mean_rewards': curve,
        'episodes': [batch * (i + 1) for i in range(len(curve))],
        'max_average_reward': max(curve), 'episodes_to_target': -1}))


def domain_id_for_test(index: int) -> int:
    """``claim_domain_for_test`` held until this process ends."""
    _CLAIMS.append(claim_domain_for_test(index))
    return _CLAIMS[-1].domain_id


class RosClient:
    """An rclpy node in its own Context, for talking to node processes from a test."""

    def __init__(self, domain_id: int, name: str = 'test_client'):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return predicate()

    def wait_for_service(self, client, timeout: float = 30.0, proc: NodeProcess | None = None):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if client.wait_for_service(timeout_sec=0.2):
                return
            if proc is not None and not proc.alive():
                raise RuntimeError(f'{proc.executable} exited ({proc.proc.returncode}) before '
                                   f'serving {client.srv_name}:\n{proc.output()[-3000:]}')
        raise TimeoutError(f'service {client.srv_name} not available after {timeout} s' +
                           (f'\n{proc.output()[-3000:]}' if proc else ''))

    def call(self, client, request, timeout: float = 60.0):
        future = client.call_async(request)
        if not self.spin_until(future.done, timeout):
            client.remove_pending_request(future)
            raise TimeoutError(f'no response from {client.srv_name} within {timeout} s')
        return future.result()

    def wait_future(self, future, timeout: float):
        if not self.spin_until(future.done, timeout):
            raise TimeoutError(f'future not done within {timeout} s')
        return future.result()

    def close(self) -> None:
        try:
            self.executor.shutdown()
            self.node.destroy_node()
        finally:
            self.rclpy.try_shutdown(context=self.context)


def lifecycle_manager(launch, namespace: str, nodes, autostart: bool = False, **params):
    """A lifecycle_manager process (the ``launch`` fixture) managing ``nodes`` in
    ``namespace``."""
    from latent_policy_lifecycle import lifecycle as lc
    return launch(lc.PACKAGE, lc.MANAGER, namespace=namespace,
                  params={**lc.manager_parameters(nodes, autostart), **params})


def lifecycle_manager_clients(ros_client: RosClient, namespace: str):
    """(manage_nodes, is_active) clients of the manager in ``namespace``."""
    from std_srvs.srv import Trigger

    from latent_policy_common import graph_contract as gc
    from latent_policy_msgs.srv import ManageLifecycleNodes
    base = f'{namespace}/{gc.LIFECYCLE_MANAGER}'
    return (ros_client.node.create_client(ManageLifecycleNodes, gc.private(base, gc.MANAGE_NODES)),
            ros_client.node.create_client(Trigger, gc.private(base, gc.IS_ACTIVE)))


def lifecycle_command(ros_client: RosClient, manage, command: int, timeout: float = 300.0):
    """The manager's answer to one ManageLifecycleNodes command."""
    from latent_policy_msgs.srv import ManageLifecycleNodes
    return ros_client.call(manage, ManageLifecycleNodes.Request(command=command), timeout)


def subscribe_diagnostics(ros_client: RosClient, into: list) -> None:
    """Every DiagnosticStatus on /diagnostics appended to ``into``."""
    from diagnostic_msgs.msg import DiagnosticArray

    from latent_policy_common import graph_contract as gc
    from latent_policy_common.node_runtime import qos_profile
    ros_client.node.create_subscription(DiagnosticArray, gc.DIAGNOSTICS.name,
                                        lambda m: into.extend(m.status),
                                        qos_profile(gc.DIAGNOSTICS))


_TRANSITION_LINE = re.compile(r'\[(\d+\.\d+)\] \[[^\]]*\]: (configure|activate|deactivate|'
                              r'cleanup|shutdown): \w+ -> \w+')


def logged_transitions(logs: dict[str, Path]) -> list[tuple[str, str]]:
    """(node, transition) from each node's own log (``{node: log file}``; ManagedNode logs
    every transition it makes), in the order of their time stamps: the order the transitions
    really happened in (one host clock), which the arrival order of their transition events at
    a subscriber need not be."""
    seen = []
    for node, path in logs.items():
        for m in _TRANSITION_LINE.finditer(Path(path).read_text()):
            seen.append((float(m.group(1)), node, m.group(2)))
    return [(n, t) for _, n, t in sorted(seen)]
