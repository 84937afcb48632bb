"""Campaign profiles: one configuration made of the cores' own configs, loaded from YAML.

A :class:`Profile` nests a section per part of the study (LeRobot's ``TrainPipelineConfig`` is
the model): ``dataset``, ``models``, ``evaluation`` (the evaluator's own
:class:`evaluator.settings.EvaluationSettings`), ``em``, ``policies``, ``baseline``,
``faithful_em`` and ``simulator``, plus the campaign's one ``seed``.  The dataclass defaults are
the paper's sizes (Section 6); a default that belongs to a core is taken from it (evaluation
settings, the train config's epochs and model ids), never copied.

The shipped profiles are YAML files in ``config/profiles/`` (installed to
``share/latent_campaign/config/profiles``): ``paper``, ``study`` (the paper's sizes that its
findings need, within 3 hours on 2 CPU cores), ``quick`` (2 CPU cores) and ``tiny`` (tests).  A
file names the profile it starts from with ``base:`` and states only what differs, so each
profile reads as its deviations.  :func:`load_profile` resolves a file (or a shipped name) and
dotted overrides (``em.iterations=50``) into a validated Profile: an unknown key or a value of
the wrong type is a :class:`ConfigError` naming it (docs/campaign.md, "Configurations").
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, is_dataclass, replace
import math
from pathlib import Path
import types
import typing
from typing import Any, Iterable, Mapping, Union

import yaml

from evaluator.ros_conversions import GOAL_SETTINGS
from evaluator.settings import EvaluationSettings
from generative_models import grid
from latent_policy_commander.processes import install_prefix


class ConfigError(ValueError):
    """A configuration that cannot be loaded; the message names the key and what it expects."""


@dataclass(frozen=True)
class DatasetConfig:
    """1. The demonstration data set (``build_demonstrations``; its seed is the profile's)."""

    size: int = 15750
    """Demonstrations (the paper's 15750)."""
    planner: str = 'v1'
    """yumi_sim_bridge.demonstrations.PLANNERS entry ('v1': the study's minimum-jerk planner;
    'human': human-like variation)."""

    def __post_init__(self) -> None:
        if self.size < 1:
            raise ValueError(f'size must be >= 1, got {self.size}')


@dataclass(frozen=True)
class ModelsConfig:
    """2. The generative models (``train_generative_model``): which, and how trained."""

    train_config: str = 'paper'
    """generative_models.grid.PROFILES entry giving epochs, lr, batch size, beta schedule and
    checkpointing."""
    ids: tuple[str, ...] = ()
    """Grid ids (generative_models.grid); empty: the train config's models (grid.grid: all 18
    for 'paper' and 'study', grid.QUICK_IDS for 'quick')."""
    vae_epochs: int = 0
    """Epochs of each beta-VAE; 0: the train config's."""
    gan_epochs: int = 0
    """Epochs of each InfoGAN; 0: the train config's."""

    def __post_init__(self) -> None:
        if self.train_config not in grid.PROFILES:
            raise ValueError(f'unknown train_config {self.train_config!r}; expected one of '
                             f'{sorted(grid.PROFILES)}')
        if not self.ids:
            try:
                ids = tuple(s.model_id for s in grid.grid(self.train_config))
            except ValueError as e:
                raise ValueError(f'ids: train_config {self.train_config!r} names no grid; give '
                                 'the model ids') from e
            object.__setattr__(self, 'ids', ids)
        if len(set(self.ids)) != len(self.ids):
            raise ValueError(f'ids must be distinct grid ids, got {list(self.ids)}')
        for model_id in self.ids:
            grid.get_spec(model_id)  # raises naming the grid's ids
        for name, family in (('vae_epochs', grid.FAMILY_VAE),
                             ('gan_epochs', grid.FAMILY_INFOGAN)):
            if getattr(self, name) == 0:
                object.__setattr__(self, name,
                                   grid.profile_config(self.train_config, family).epochs)
            if getattr(self, name) < 1:
                raise ValueError(f'{name} must be >= 1, got {getattr(self, name)}')

    def epochs(self, model_id: str) -> int:
        """The epochs ``model_id`` trains for (by its grid family)."""
        family = grid.get_spec(model_id).family
        return self.vae_epochs if family == grid.FAMILY_VAE else self.gan_epochs


@dataclass(frozen=True)
class EMSection:
    """4. EM policy training (Algorithm 1): what the TrainPolicy goal carries of em_trainer's
    EMConfig, under EMConfig's names.  (em_trainer.em imports torch, 4 s: not imported here;
    tests/latent_campaign/test_profiles.py checks the defaults against EMConfig's.)"""

    iterations: int = 50
    """EM iterations of each run (EMConfig.iterations)."""
    batch_size: int = 64
    """N of Algorithm 1: episodes per iteration (EMConfig.batch_size)."""
    reward_target: float = 0.3
    """Mean batch reward whose first crossing is 'episodes to target' (the campaign's, not
    EMConfig's 0.5)."""

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise ValueError(f'iterations must be >= 1, got {self.iterations}')
        if self.batch_size < 2:
            raise ValueError(f'batch_size must be >= 2, got {self.batch_size}')
        if not (math.isfinite(self.reward_target) and 0.0 <= self.reward_target <= 1.0):
            raise ValueError(f'reward_target must lie in [0, 1], got {self.reward_target}')


def _seeds(seeds: tuple[int, ...], allow_empty: bool) -> None:
    if (not seeds and not allow_empty) or len(set(seeds)) != len(seeds) or any(
            s < 0 for s in seeds):
        raise ValueError(f'seeds must be distinct integers >= 0, got {list(seeds)}')


@dataclass(frozen=True)
class PoliciesConfig:
    """4. The latent EM runs: every model x seed."""

    seeds: tuple[int, ...] = (0, 1, 2)
    label_budgets: tuple[int, ...] = (600, 1200)
    """Episode budgets at which the report gives each model's label as well (the maximum of
    the seed-averaged curve over the iterations within the budget)."""

    def __post_init__(self) -> None:
        _seeds(self.seeds, allow_empty=False)
        if any(b < 1 for b in self.label_budgets):
            raise ValueError(f'label_budgets must be episodes >= 1, got '
                             f'{list(self.label_budgets)}')


@dataclass(frozen=True)
class BaselineConfig:
    """5. The trajectory-space baseline (EM over the 553-dim trajectory, no model)."""

    enabled: bool = True
    iterations: int = 0
    """EM iterations of each baseline run (0: em.iterations, the latent runs' budget)."""
    seeds: tuple[int, ...] = ()
    """Seeds of the baseline (empty: policies.seeds)."""
    kinds: tuple[str, ...] = ('white',)
    """Trajectory-space baseline kinds, each run on the baseline seeds for the baseline's
    budget (em_trainer.baseline: 'white', v1's 553 velocities; 'rbf<K>', K radial-basis
    weights per joint); data efficiency is reported against each."""

    def __post_init__(self) -> None:
        if self.iterations < 0:
            raise ValueError(f'iterations must be >= 0, got {self.iterations}')
        _seeds(self.seeds, allow_empty=True)
        if not self.kinds or len(set(self.kinds)) != len(self.kinds):
            raise ValueError(f'kinds must be distinct baseline kinds, got {list(self.kinds)}')


@dataclass(frozen=True)
class FaithfulEMConfig:
    """6. EM with eqs. (5)/(6) as written (em_config 'paper'), or one change at a time, on
    every model."""

    seeds: tuple[int, ...] = ()
    """Seeds of the comparison (each of ``configs`` on every model; empty: the stage is
    skipped)."""
    configs: tuple[str, ...] = ('paper',)
    """Named EM configurations of the stage (em_trainer.em.EM_CONFIGS: 'paper', v1's eqs.
    (5)/(6) as written; 'paper_same_m_updates', 'kl_weight_1', ...: one change at a time)."""

    def __post_init__(self) -> None:
        _seeds(self.seeds, allow_empty=True)
        if not self.configs or len(set(self.configs)) != len(self.configs):
            raise ValueError(f'configs must be distinct EM configuration names, got '
                             f'{list(self.configs)}')


@dataclass(frozen=True)
class SimulatorConfig:
    """The yumi_sim node of every job graph."""

    execution_mode: str = 'kinematic'
    """yumi_sim's execution_mode parameter."""


# The EvaluationSettings fields the campaign's EvaluateModel goal carries (each under its own
# name: evaluator.ros_conversions.settings_to_goal; 0 / empty there is the default).
_CARRIED = ('seed', 'measures', *GOAL_SETTINGS)


@dataclass(frozen=True)
class Profile:
    """Every size of a campaign (paper Section 6 values by default: the ``paper`` profile)."""

    name: str
    seed: int = 0
    """The campaign's one seed: data set, model training, simulator and evaluation
    (evaluation.seed is set from it)."""
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    models: ModelsConfig = field(default_factory=ModelsConfig)
    evaluation: EvaluationSettings = field(default_factory=EvaluationSettings)
    """3. Model evaluation (Appendix B / Section 6.3): the evaluator's settings."""
    em: EMSection = field(default_factory=EMSection)
    policies: PoliciesConfig = field(default_factory=PoliciesConfig)
    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    faithful_em: FaithfulEMConfig = field(default_factory=FaithfulEMConfig)
    simulator: SimulatorConfig = field(default_factory=SimulatorConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f'seed must be an integer >= 0, got {self.seed!r}')
        if self.evaluation.seed != self.seed:
            object.__setattr__(self, 'evaluation', replace(self.evaluation, seed=self.seed))
        default = EvaluationSettings()
        fixed = [f.name for f in fields(EvaluationSettings) if f.name not in _CARRIED
                 and getattr(self.evaluation, f.name) != getattr(default, f.name)]
        if fixed:
            raise ValueError(
                f"evaluation.{fixed[0]}: the campaign's EvaluateModel goal does not carry it, "
                f'so it must keep its default {getattr(default, fixed[0])!r} (the goal carries '
                f'{", ".join(s for s in _CARRIED if s != "seed")})')

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration as plain data (lists, no tuples; JSON and YAML safe);
        :meth:`from_dict` reads it back to an equal Profile."""
        return _plain(self)

    def to_yaml(self) -> str:
        """The resolved configuration as YAML (sections as blocks, lists on one line)."""
        return yaml.dump(self.to_dict(), Dumper=_Dumper, sort_keys=False, width=99)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = '') -> Profile:
        """A Profile from plain data, strictly: every key known, every value of its type."""
        try:
            return _build(cls, data, '')
        except ConfigError as e:
            raise ConfigError(f'{source}: {e}' if source else str(e)) from None


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(list, lambda d, v: d.represent_sequence(
    'tag:yaml.org,2002:seq', v, flow_style=True))


# --- plain data <-> dataclasses ------------------------------------------------------------
# Keys of a section that a configuration does not set (derived), with the reason.
_DERIVED: dict[tuple[Any, str], str] = {
    (EvaluationSettings, 'seed'): 'it is the top-level seed (one seed for the data set, the '
                                  'models, the simulator and the evaluation)'}


def _keys(cls) -> list[str]:
    return [f.name for f in fields(cls) if (cls, f.name) not in _DERIVED]


def _plain(obj: Any) -> Any:
    if is_dataclass(obj):
        return {k: _plain(getattr(obj, k)) for k in _keys(type(obj))}
    if isinstance(obj, (tuple, list)):
        return [_plain(v) for v in obj]
    return obj


def _join(where: str, key: str) -> str:
    return f'{where}.{key}' if where else key


def _type_name(tp: Any) -> str:
    if typing.get_origin(tp) is tuple:
        return f'a list of {_type_name(typing.get_args(tp)[0])}'
    if typing.get_origin(tp) in (Union, types.UnionType):
        return ' or '.join(_type_name(a) for a in typing.get_args(tp))
    if tp is type(None):
        return 'null'
    if is_dataclass(tp):
        return 'a mapping'
    return {bool: 'true/false', int: 'an integer', float: 'a number', str: 'a string'}.get(
        tp, str(tp))


def _coerce(value: Any, tp: Any, where: str) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if is_dataclass(tp):
        return _build(tp, value, where)
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if value is None or len(inner) != 1:
            raise ConfigError(f'{where}: expected {_type_name(tp)}, got {value!r}')
        try:
            return _coerce(value, inner[0], where)
        except ConfigError:
            raise ConfigError(f'{where}: expected {_type_name(tp)}, got {value!r}') from None
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f'{where}: expected {_type_name(tp)}, got {value!r}')
        return tuple(_coerce(v, args[0], f'{where}[{i}]') for i, v in enumerate(value))
    ok = {bool: isinstance(value, bool),
          int: isinstance(value, int) and not isinstance(value, bool),
          float: isinstance(value, (int, float)) and not isinstance(value, bool),
          str: isinstance(value, str)}.get(tp)
    if ok is None:
        raise ConfigError(f'{where}: unsupported field type {tp!r}')
    if not ok and tp is float and isinstance(value, str):
        try:  # YAML 1.1 reads 1e-3 (no dot) as a string
            return float(value)
        except ValueError:
            pass
    if not ok:
        raise ConfigError(f'{where}: expected {_type_name(tp)}, got {value!r} '
                          f'({type(value).__name__})')
    return float(value) if tp is float else value


def _build(cls, data: Any, where: str):
    if not isinstance(data, Mapping):
        raise ConfigError(f'{where or "the configuration"}: expected a mapping of '
                          f'{", ".join(_keys(cls))}; got {data!r}')
    valid = _keys(cls)
    for key in data:
        if (cls, key) in _DERIVED:
            raise ConfigError(f'{_join(where, key)} cannot be set: {_DERIVED[cls, key]}')
        if key not in valid:
            raise ConfigError(f'unknown key {_join(where, str(key))!r}; valid keys'
                              f'{" of " + where if where else ""}: {", ".join(valid)}')
    hints = typing.get_type_hints(cls)
    kw = {k: _coerce(v, hints[k], _join(where, k)) for k, v in data.items()}
    if cls is Profile and 'name' not in kw:
        raise ConfigError('name: a profile needs a name')
    try:
        return cls(**kw)
    except (TypeError, ValueError) as e:
        if isinstance(e, ConfigError):
            raise
        raise ConfigError(f'{where}: {e}' if where else str(e)) from None


# --- files, names and overrides ------------------------------------------------------------
def profiles_dir() -> Path:
    """The shipped profiles: the installed share folder, else this source tree's."""
    installed = install_prefix() / 'latent_campaign' / 'share' / 'latent_campaign' / 'config' \
        / 'profiles'
    if installed.is_dir():
        return installed
    source = Path(__file__).resolve().parents[1] / 'config' / 'profiles'
    if not source.is_dir():
        raise FileNotFoundError(f'no shipped profiles at {installed} or {source}: run '
                                'scripts/setup.sh (colcon build) first')
    return source


def profile_names() -> list[str]:
    return sorted(p.stem for p in profiles_dir().glob('*.yaml'))


def _base_path(base: str, near: Path) -> Path:
    if base.endswith(('.yaml', '.yml')) or '/' in base:
        path = Path(base)
        return path if path.is_absolute() else near / path
    path = profiles_dir() / f'{base}.yaml'
    if not path.is_file():
        raise ConfigError(f'base: no shipped profile {base!r}; expected one of '
                          f'{profile_names()} or a .yaml path')
    return path


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` on ``base``: mappings merge key by key, anything else (lists too) replaces."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(v, Mapping) and isinstance(
            out.get(k), Mapping) else v
    return out


def read_tree(path: Path, _chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """A profile file as plain data with its ``base:`` chain merged in (the file's name is
    its stem unless it says ``name:``)."""
    path = Path(path).resolve()
    if path in _chain:
        raise ConfigError(f'{path}: base chain loops ({" -> ".join(p.name for p in _chain)} '
                          f'-> {path.name})')
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as e:
        raise ConfigError(f'cannot read configuration {path}: {e.strerror}') from None
    except yaml.YAMLError as e:
        raise ConfigError(f'{path}: not valid YAML: {e}') from None
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ConfigError(f'{path}: expected a mapping at the top, got {type(data).__name__}')
    data = dict(data)
    data.setdefault('name', path.stem)
    base = data.pop('base', None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ConfigError(f'{path}: base: expected a profile name or a .yaml path, got {base!r}')
    return merge(read_tree(_base_path(base, path.parent), (*_chain, path)), data)


def check_key(key: str) -> list[str]:
    """A dotted key as its path, when it names a field of Profile (else a ConfigError naming
    the unknown part and the valid keys where it failed)."""
    path = key.split('.')
    cls: Any = Profile
    for i, part in enumerate(path):
        where = '.'.join(path[:i])
        if not is_dataclass(cls):
            raise ConfigError(f'{key!r}: {where} is a value, not a section')
        if (cls, part) in _DERIVED:
            raise ConfigError(f'{key} cannot be set: {_DERIVED[cls, part]}')
        if part not in _keys(cls):
            raise ConfigError(f'unknown key {key!r}: no {part!r}'
                              f'{" in " + where if where else ""}; valid keys'
                              f'{" of " + where if where else ""}: {", ".join(_keys(cls))}')
        cls = typing.get_type_hints(cls)[part]
    return path


def parse_override(text: str) -> tuple[list[str], Any]:
    """``'em.iterations=50'`` -> (['em', 'iterations'], 50): the value is a YAML scalar or
    flow collection (``[0, 1]``, ``null``, ``true``); the key must name a field."""
    key, sep, raw = text.partition('=')
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f'override {text!r}: expected KEY=VALUE, e.g. em.iterations=50')
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError as e:
        raise ConfigError(f'override {text!r}: the value is not YAML: {e}') from None
    try:
        return check_key(key), value
    except ConfigError as e:
        raise ConfigError(f'override {e}') from None


def _nest(path: list[str], value: Any) -> dict[str, Any]:
    for part in reversed(path):
        value = {part: value}
    return value


def apply_overrides(tree: Mapping[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """``overrides`` (``'KEY=VALUE'``) on the plain config ``tree``, in order (a mapping value
    merges into its section)."""
    out = dict(tree)
    for text in overrides:
        out = merge(out, _nest(*parse_override(text)))
    return out


def updated(profile: Profile, values: Mapping[str, Any]) -> Profile:
    """``profile`` with the dotted keys of ``values`` set (``{'em.iterations': 2}``), validated
    as a loaded file is."""
    tree = profile.to_dict()
    for key, value in values.items():
        tree = merge(tree, _nest(check_key(key), _plain(value)))
    return Profile.from_dict(tree)


def load_profile(config: str | Path | None = None, name: str | None = None,
                 overrides: Iterable[str] = ()) -> Profile:
    """The resolved profile of a file ``config`` or a shipped profile ``name`` (exactly one),
    with ``overrides`` (``'KEY=VALUE'``, dotted keys) applied in order."""
    if (config is None) == (name is None):
        raise ConfigError('give a configuration file or a profile name (one of them)')
    if config is not None:
        path = Path(config)
    else:
        path = profiles_dir() / f'{name}.yaml'
        if not path.is_file():
            raise ConfigError(f'no profile {name!r}; expected one of {profile_names()}')
    overrides = list(overrides)
    tree = apply_overrides(read_tree(path), overrides)
    return Profile.from_dict(tree, source=str(path) + (' with --set ' + ' '.join(
        overrides) if overrides else ''))


# --- manifests written before the profile nested its sections --------------------------------
# Flat field of the old Profile -> its place now.  Old campaign folders (and results/study's
# committed manifest.json) hold the flat form; they still resume and are still read.
LEGACY_FIELDS = {
    'dataset_size': 'dataset.size', 'planner': 'dataset.planner',
    'models': 'models.ids', 'vae_epochs': 'models.vae_epochs',
    'gan_epochs': 'models.gan_epochs', 'train_config': 'models.train_config',
    'gamma': 'evaluation.mmd_gamma', 'num_interventions': 'evaluation.interventions',
    'samples_per_intervention': 'evaluation.samples_per_intervention',
    'resamples': 'evaluation.resamples', 'permutations': 'evaluation.permutations',
    'eta': 'evaluation.significance', 'l3_anchors': 'evaluation.l3_anchors',
    'l3_points': 'evaluation.l3_points', 'l3_train': 'evaluation.l3_train',
    'l3_epsilon': 'evaluation.l3_epsilon', 'pr_samples': 'evaluation.pr_samples',
    'pr_k': 'evaluation.pr_k', 'policy_seeds': 'policies.seeds',
    'em_iterations': 'em.iterations', 'em_batch_size': 'em.batch_size',
    'reward_target': 'em.reward_target', 'baseline': 'baseline.enabled',
    'baseline_iterations': 'baseline.iterations', 'baseline_seeds': 'baseline.seeds',
    'faithful_seeds': 'faithful_em.seeds', 'execution_mode': 'simulator.execution_mode',
    'baseline_kinds': 'baseline.kinds', 'faithful_em_configs': 'faithful_em.configs',
    'label_budgets': 'policies.label_budgets',
}
# Flat fields that configured nothing: the train config's batch size applied (256), and
# ``extra`` was never read.
LEGACY_UNUSED = ('batch_size', 'extra')


def is_legacy(config: Mapping[str, Any]) -> bool:
    return not isinstance(config.get('dataset'), Mapping) and any(
        k in config for k in LEGACY_FIELDS)


def from_legacy(config: Mapping[str, Any]) -> dict[str, Any]:
    """A flat (pre-nesting) manifest config as the nested plain data of today's Profile."""
    out: dict[str, Any] = {}
    for key, value in config.items():
        if key in LEGACY_UNUSED:
            continue
        if key in ('name', 'seed'):
            out[key] = value
            continue
        if key not in LEGACY_FIELDS:
            raise ConfigError(f'unknown key {key!r} in a flat (older) profile config')
        section, leaf = LEGACY_FIELDS[key].split('.')
        out.setdefault(section, {})[leaf] = value
    return out


def stored_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """A manifest's 'config' in today's nested form (older flat ones converted)."""
    return from_legacy(config) if is_legacy(config) else dict(config)


def profile_from_manifest(config: Mapping[str, Any]) -> Profile:
    """The Profile a manifest's 'config' describes (nested or the older flat form)."""
    return Profile.from_dict(stored_config(config), source='manifest.json config')


def differences(a: Any, b: Any, where: str = '') -> list[str]:
    """Dotted keys where the plain configs ``a`` and ``b`` differ ('key: a -> b')."""
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return [d for k in dict.fromkeys([*a, *b])
                for d in differences(a.get(k, '<absent>'), b.get(k, '<absent>'),
                                     _join(where, str(k)))]
    return [] if a == b else [f'{where}: {a!r} -> {b!r}']


PROFILES = {name: load_profile(name=name) for name in profile_names()}
PAPER, STUDY, QUICK, TINY = (PROFILES[n] for n in ('paper', 'study', 'quick', 'tiny'))
