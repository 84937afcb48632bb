"""The YuMi URDF the simulator loads, generated at runtime from rtb-data 1.1.0.

The source is ``rtbdata/xacro/yumi_description/urdf/yumi.urdf`` (BSD-2, Orebro University), left
untouched in site-packages.  :func:`generated_urdf` writes a modified copy into a cache folder
keyed by the sha256 of its content:

* every visual uses the *coarse* meshes (the fine ``link_6.stl`` has stray geometry), further
  simplified by vertex clustering on a MESH_CELL grid (47k -> 11k triangles per arm, so the
  128 x 128 TinyRenderer image takes a few ms) and written beside the URDF, referenced by
  relative path so no pybullet search path is needed;
* collision elements are removed: the simulator never computes contacts (physics mode is
  velocity control of the right arm; table penetration is checked kinematically instead);
* links without ``<inertial>`` get a tiny one (pybullet would otherwise give them 1 kg and warn);
* a massless-looking link ``yumi_tcp_r`` is attached to ``yumi_link_7_r`` by a fixed joint
  0.1142 m along link_7's z axis (ABB's servo-gripper tool data, shared/notes/yumi.md);
* Gazebo plugins and transmissions are dropped.

:func:`right_arm_chain` parses the same generated file into the fixed joint origins that the
batched forward kinematics (:mod:`yumi_sim_bridge.kinematics`) multiplies, so FK and pybullet
always describe one model.
"""
from __future__ import annotations

from dataclasses import dataclass
import hashlib
import os
from pathlib import Path
import shutil
import tempfile
import xml.etree.ElementTree as ET

import numpy as np

try:  # rtb-data==1.1.0 ships the YuMi description; its absence is reported where it is needed
    import rtbdata
except ImportError:  # pragma: no cover - environment problem
    rtbdata = None
from latent_policy_common import contracts

# ABB servo-gripper tool data: the TCP lies 0.1142 m along link_7's z axis (shared/notes/yumi.md).
TCP_OFFSET = 0.1142
TCP_LINK = 'yumi_tcp_r'
TCP_JOINT = 'yumi_tcp_r_joint'
RIGHT_FLANGE_LINK = 'yumi_link_7_r'
WORLD_LINK = 'world'
URDF_NAME = 'yumi_tcp.urdf'
CACHE_ENV = 'YUMI_SIM_CACHE'  # overrides the cache folder (default ~/.cache/yumi_sim_bridge)
_GENERATOR_VERSION = '2'  # bump when the rewrite rules change
MESH_CELL = 0.005  # m, vertex-clustering grid of the rendered meshes
MESH_DIR = 'meshes'

# Tiny inertial for links the source leaves without one (kg, kg m^2).
_TINY_MASS = 1e-3
_TINY_INERTIA = 1e-6


def rtbdata_yumi_dir() -> Path:
    """The ``yumi_description`` folder inside the installed rtb-data (1.1.0 ships YuMi)."""
    if rtbdata is None:  # pragma: no cover - environment problem
        raise RuntimeError('rtb-data==1.1.0 is required for the YuMi model '
                           '(pip install rtb-data==1.1.0)')
    root = Path(rtbdata.__file__).resolve().parent / 'xacro' / 'yumi_description'
    if not (root / 'urdf' / 'yumi.urdf').is_file():
        raise RuntimeError(f'{root}/urdf/yumi.urdf not found; YuMi ships only with '
                           'rtb-data==1.1.0 (2.x dropped it)')
    return root


def _coarse_mesh(filename: str, root: Path) -> Path:
    """Map ``package://yumi_description/meshes/[gripper/]X.stl`` to the coarse mesh file."""
    prefix = 'package://yumi_description/'
    if not filename.startswith(prefix):
        raise ValueError(f'unexpected mesh reference {filename!r} in the YuMi URDF')
    rel = Path(filename[len(prefix):])
    if 'coarse' not in rel.parts:
        rel = rel.parent / 'coarse' / rel.name
    path = root / rel
    if not path.is_file():
        raise RuntimeError(f'coarse mesh {path} missing from rtb-data')
    return path


def read_stl(path: str | os.PathLike) -> np.ndarray:
    """Triangles (T, 3, 3) of a binary STL file."""
    data = Path(path).read_bytes()
    if len(data) < 84:
        raise ValueError(f'{path}: not a binary STL file')
    count = int(np.frombuffer(data, dtype='<u4', count=1, offset=80)[0])
    facet = np.dtype([('normal', '<f4', 3), ('v', '<f4', (3, 3)), ('attr', '<u2')])
    if len(data) != 84 + count * facet.itemsize:
        raise ValueError(f'{path}: not a binary STL file (size does not match its count)')
    return np.frombuffer(data, dtype=facet, count=count, offset=84)['v'].astype(np.float64)


def stl_bytes(triangles: np.ndarray) -> bytes:
    """Binary STL of (T, 3, 3) triangles, with facet normals."""
    tri = np.asarray(triangles, dtype=np.float64)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)
    facet = np.dtype([('normal', '<f4', 3), ('v', '<f4', (3, 3)), ('attr', '<u2')])
    out = np.zeros(tri.shape[0], dtype=facet)
    out['normal'] = normal
    out['v'] = tri
    header = b'yumi_sim_bridge vertex-clustered mesh'.ljust(80, b' ')
    return header + np.uint32(tri.shape[0]).tobytes() + out.tobytes()


def cluster_mesh(triangles: np.ndarray, cell: float = MESH_CELL) -> np.ndarray:
    """Simplify a mesh by vertex clustering: vertices in one grid cell merge to their mean.

    Degenerate and duplicate triangles are dropped.  Deterministic.
    """
    verts = triangles.reshape(-1, 3)
    keys = np.floor(verts / cell).astype(np.int64)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    counts = np.bincount(inverse)
    centres = np.stack([np.bincount(inverse, weights=verts[:, k]) / counts for k in range(3)],
                       axis=1)
    faces = inverse.reshape(-1, 3)
    keep = ((faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])
            & (faces[:, 0] != faces[:, 2]))
    faces = faces[keep]
    _, first = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
    return centres[faces[np.sort(first)]]


def _add_inertial(link: ET.Element, mass: float = _TINY_MASS,
                  inertia: float = _TINY_INERTIA) -> None:
    inertial = ET.SubElement(link, 'inertial')
    ET.SubElement(inertial, 'origin', xyz='0 0 0', rpy='0 0 0')
    ET.SubElement(inertial, 'mass', value=repr(mass))
    ET.SubElement(inertial, 'inertia', ixx=repr(inertia), ixy='0', ixz='0', iyy=repr(inertia),
                  iyz='0', izz=repr(inertia))


def _source_key(root_dir: Path) -> str:
    """sha256 over everything the generated files depend on."""
    h = hashlib.sha256(f'v{_GENERATOR_VERSION} cell={MESH_CELL!r} tcp={TCP_OFFSET!r}'.encode())
    h.update((root_dir / 'urdf' / 'yumi.urdf').read_bytes())
    for mesh in sorted((root_dir / 'meshes').rglob('coarse/*.stl')):
        h.update(str(mesh.relative_to(root_dir)).encode())
        h.update(mesh.read_bytes())
    return h.hexdigest()[:16]


def write_model(dest: str | os.PathLike) -> Path:
    """Write the modified URDF and its simplified meshes into ``dest``; returns the URDF path."""
    dest = Path(dest)
    root_dir = rtbdata_yumi_dir()
    tree = ET.parse(root_dir / 'urdf' / 'yumi.urdf')
    robot = tree.getroot()
    for tag in ('gazebo', 'transmission'):
        for el in robot.findall(tag):
            robot.remove(el)
    written: dict[Path, str] = {}
    for link in robot.findall('link'):
        for col in link.findall('collision'):
            link.remove(col)
        for mesh in link.iter('mesh'):
            src = _coarse_mesh(mesh.get('filename', ''), root_dir)
            if src not in written:
                rel = Path(MESH_DIR) / '_'.join(src.relative_to(root_dir / 'meshes').parts)
                (dest / rel).parent.mkdir(parents=True, exist_ok=True)
                (dest / rel).write_bytes(stl_bytes(cluster_mesh(read_stl(src))))
                written[src] = rel.as_posix()
            mesh.set('filename', written[src])
        if link.find('inertial') is None:
            _add_inertial(link)
    if robot.find(f"link[@name='{RIGHT_FLANGE_LINK}']") is None:
        raise RuntimeError(f'{RIGHT_FLANGE_LINK} missing from the YuMi URDF')
    tcp = ET.SubElement(robot, 'link', name=TCP_LINK)
    _add_inertial(tcp)
    joint = ET.SubElement(robot, 'joint', name=TCP_JOINT, type='fixed')
    ET.SubElement(joint, 'origin', xyz=f'0 0 {TCP_OFFSET!r}', rpy='0 0 0')
    ET.SubElement(joint, 'parent', link=RIGHT_FLANGE_LINK)
    ET.SubElement(joint, 'child', link=TCP_LINK)
    ET.indent(tree)
    body = ET.tostring(robot, encoding='unicode')
    text = (f'<?xml version="1.0"?>\n<!-- generated by yumi_sim_bridge.urdf_model '
            f'v{_GENERATOR_VERSION} from rtb-data yumi_description/urdf/yumi.urdf (BSD-2, '
            f'Orebro University); do not edit -->\n{body}\n')
    path = dest / URDF_NAME
    path.write_text(text)
    return path


def cache_dir() -> Path:
    """Cache folder for generated files: $YUMI_SIM_CACHE, else ~/.cache/yumi_sim_bridge."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    return Path.home() / '.cache' / 'yumi_sim_bridge'


def generated_urdf(cache: str | os.PathLike | None = None) -> Path:
    """Path of the generated URDF, written once per source content hash.

    The folder ``<cache>/<sha256 of sources and rules>/`` is built in a temp folder and renamed
    into place, so concurrent processes see it complete or not at all.
    """
    root_dir = rtbdata_yumi_dir()
    key = _source_key(root_dir)
    candidates = [Path(cache)] if cache is not None else [
        cache_dir(), Path(tempfile.gettempdir()) / 'yumi_sim_bridge']
    last_error: OSError | None = None
    for base in candidates:
        folder = base / key
        if (folder / URDF_NAME).is_file():
            return folder / URDF_NAME
        try:
            base.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f'.{key}.', dir=base))
            try:
                write_model(tmp)
                os.replace(tmp, folder)
            except OSError:
                shutil.rmtree(tmp, ignore_errors=True)
                if not (folder / URDF_NAME).is_file():  # not a concurrent writer's win
                    raise
            return folder / URDF_NAME
        except OSError as exc:  # unwritable cache: try the next candidate
            last_error = exc
    raise RuntimeError(f'cannot write the generated URDF to any of {candidates}: {last_error}')


def _floats(text: str | None, n: int = 3) -> np.ndarray:
    vals = np.array([float(v) for v in (text or ' '.join(['0'] * n)).split()])
    if vals.shape != (n,):
        raise ValueError(f'expected {n} numbers, got {text!r}')
    return vals


def origin_matrix(xyz: np.ndarray, rpy: np.ndarray) -> np.ndarray:
    """URDF origin as a 4x4 transform: R = Rz(yaw) Ry(pitch) Rx(roll), then translate."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rot = np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = xyz
    return out


@dataclass(frozen=True)
class ArmChain:
    """Fixed transforms of the right arm, as the URDF states them.

    ``base`` maps world to the parent frame of the first joint's origin (the fixed chain
    world -> yumi_base_link -> yumi_body), ``origins[j]`` is joint j's origin in its parent link
    (4x4), every joint rotates about its local z, and ``tool`` maps link_7 to the TCP.
    """

    base: np.ndarray      # (4, 4)
    origins: np.ndarray   # (7, 4, 4)
    axes: np.ndarray      # (7, 3), all (0, 0, 1) for YuMi
    tool: np.ndarray      # (4, 4)
    lower: np.ndarray     # (7,)
    upper: np.ndarray     # (7,)
    velocity: np.ndarray  # (7,)


def right_arm_chain(path: str | os.PathLike) -> ArmChain:
    """Parse the generated URDF into the right arm's chain (joints in contracts.JOINT_NAMES)."""
    robot = ET.parse(path).getroot()
    joints = {j.get('name'): j for j in robot.findall('joint')}
    by_child = {j.find('child').get('link'): j for j in joints.values()}

    def origin(j: ET.Element) -> np.ndarray:
        o = j.find('origin')
        if o is None:
            return np.eye(4)
        return origin_matrix(_floats(o.get('xyz')), _floats(o.get('rpy')))

    first = joints[contracts.JOINT_NAMES[0]]
    base = np.eye(4)
    link = first.find('parent').get('link')
    while link in by_child:  # walk the fixed joints up to the root
        j = by_child[link]
        if j.get('type') != 'fixed':
            raise ValueError(f'joint {j.get("name")} above the right arm is not fixed')
        base = origin(j) @ base
        link = j.find('parent').get('link')
    origins, axes, lower, upper, vel = [], [], [], [], []
    parent = first.find('parent').get('link')
    for name in contracts.JOINT_NAMES:
        j = joints.get(name)
        if j is None:
            raise ValueError(f'joint {name} missing from {path}')
        if j.find('parent').get('link') != parent:
            raise ValueError(f'joint {name} is not next in the chain after link {parent}')
        origins.append(origin(j))
        ax = j.find('axis')
        axes.append(_floats(ax.get('xyz') if ax is not None else '1 0 0'))
        lim = j.find('limit')
        lower.append(float(lim.get('lower')))
        upper.append(float(lim.get('upper')))
        vel.append(float(lim.get('velocity')))
        parent = j.find('child').get('link')
    tool = origin(joints[TCP_JOINT])
    axes_arr = np.array(axes)
    if not np.allclose(axes_arr, [0.0, 0.0, 1.0]):
        raise ValueError('batched FK assumes every right-arm joint rotates about local z')
    return ArmChain(base=base, origins=np.array(origins), axes=axes_arr, tool=tool,
                    lower=np.array(lower), upper=np.array(upper), velocity=np.array(vel))
