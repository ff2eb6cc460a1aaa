"""Config loading and validation shared by every task and learner, the sections every learner reads
(``train``, ``model``), and the project's error types.

Configs are YAML files validated by pydantic models (``extra="forbid"``). Errors are raised as
:class:`ConfigError` with the dotted field name and, for unknown keys, the list of valid ones, so the
CLI can print one line and exit with status 2. A run that cannot go on for a reason outside the code
(a diverged loss, a full disk, an interruption) raises :class:`RunError`: one line, status 1.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal, TypeVar

import pydantic
import yaml
from pydantic import Field

M = TypeVar("M", bound=pydantic.BaseModel)


class ConfigError(ValueError):
    """A config file, key or value is wrong; the message names the field."""


class RunError(RuntimeError):
    """A run stopped for a reason the user can act on (diverged, disk full, interrupted); no bug."""


class Interrupted(RunError):
    """Ctrl-C or SIGTERM stopped a run; the message says what was kept and how to go on."""


class StrictModel(pydantic.BaseModel):
    """Base for config models: unknown keys are errors, assignments are validated, and values are
    taken as typed (strict: ``true`` is not the integer 1, ``"3"`` is not 3; an int is a float) and
    finite (``.inf`` / ``.nan`` are refused: no run trains on them)."""

    model_config = pydantic.ConfigDict(extra="forbid", validate_assignment=True, frozen=False, strict=True,
                                       allow_inf_nan=False)


def validate(model_cls: type[M], data: dict[str, Any], prefix: str = "") -> M:
    """Build ``model_cls`` from ``data``; raise :class:`ConfigError` naming the bad field."""
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'config'}: expected a mapping, got {type(data).__name__}")
    _check_keys(model_cls, data, prefix)
    try:
        return model_cls.model_validate(data)
    except pydantic.ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        if not loc:  # a check across fields: its message names the fields
            raise ConfigError(f"{prefix.rstrip('.') or 'config'}: {msg}") from None
        raise ConfigError(f"{prefix}{loc}: {msg} (got {err.get('input')!r})") from None


def _check_keys(model_cls: type[pydantic.BaseModel], data: dict[str, Any], prefix: str) -> None:
    fields = model_cls.model_fields
    for key, value in data.items():
        if key not in fields:
            raise ConfigError(
                f"unknown config key '{prefix}{key}'; valid keys: {', '.join(sorted(fields))}"
            )
        sub = fields[key].annotation
        if isinstance(value, dict) and isinstance(sub, type) and issubclass(sub, pydantic.BaseModel):
            _check_keys(sub, value, f"{prefix}{key}.")


#: the largest config file read (every real one is a few kB); a bigger file is refused before parsing
MAX_CONFIG_BYTES = 1 << 20


class _UniqueKeyLoader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses a key given twice in one mapping (PyYAML keeps the last)."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, int] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue  # "<<: *anchor" merges; the keys written here override it
                key = self.construct_object(key_node, deep=True)
                line = key_node.start_mark.line + 1
                if key in seen:
                    raise _DuplicateKey(key, seen[key], line, self._section(node))
                seen[key] = line
        return super().construct_mapping(node, deep=deep)

    def _section(self, node) -> str:
        """The dotted path of the mapping ``node`` in the document (found from the root)."""
        def find(current, target, path):
            if current is target:
                return path
            if isinstance(current, yaml.MappingNode):
                for k, v in current.value:
                    found = find(v, target, [*path, str(getattr(k, "value", k))])
                    if found is not None:
                        return found
            elif isinstance(current, yaml.SequenceNode):
                for i, v in enumerate(current.value):
                    found = find(v, target, [*path, str(i)])
                    if found is not None:
                        return found
            return None

        return ".".join(find(self._root, node, []) or [])

    def construct_document(self, node):
        self._root = node
        return super().construct_document(node)


class _DuplicateKey(Exception):
    def __init__(self, key, first: int, again: int, section: str):
        self.key, self.first, self.again, self.section = key, first, again, section


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping; a missing, oversized or malformed file, or a key given twice, is a
    :class:`ConfigError`."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    size = path.stat().st_size
    if size > MAX_CONFIG_BYTES:
        raise ConfigError(f"{path}: {size / 2**20:.1f} MB; a config file is at most "
                          f"{MAX_CONFIG_BYTES / 2**20:g} MB (is it the right file?)")
    try:
        data = yaml.load(path.read_text(encoding="utf-8"), Loader=_UniqueKeyLoader) or {}
    except _DuplicateKey as dup:
        key = f"{dup.section}.{dup.key}" if dup.section else str(dup.key)
        raise ConfigError(f"{path}: key '{key}' appears twice (lines {dup.first} and {dup.again}); "
                          "give each key once") from None
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid UTF-8 YAML ({exc.__class__.__name__})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data


#: the presets shipped in the package (``configs/`` at the repository root links here)
PRESETS = Path(__file__).resolve().parent / "configs"
YAML_SUFFIXES = (".yaml", ".yml")


def preset_names() -> list[str]:
    """The names ``avgm-arms train NAME`` accepts: the shipped configs' file stems."""
    return sorted(p.stem for p in PRESETS.glob("*.yaml"))


def preset_path(name: str) -> Path | None:
    """The shipped file of preset ``name``, or None."""
    return PRESETS / f"{name}.yaml" if name in preset_names() else None


def config_path(spec: str | Path) -> Path:
    """A config file, or a preset name (``colift_2arms``) -> its shipped file; else a one-line error."""
    path = Path(spec)
    if path.is_file():
        return path
    preset = preset_path(str(spec))
    if preset is not None:
        return preset
    if str(spec).endswith(YAML_SUFFIXES) or len(path.parts) > 1:
        raise ConfigError(f"config file not found: {spec}")
    raise ConfigError(f"unknown config '{spec}': not a file, nor a preset; presets: {', '.join(preset_names())}")


def load_config_file(spec: str | Path, _chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """Read a config file or preset and the parents it names with ``extends:``, merged.

    ``extends: other.yaml`` is a file relative to the one that names it, ``extends: colift_4arms`` (no
    suffix) a preset; the parent is read first and the file's own keys merged over it (:func:`deep_merge`:
    mappings key by key, anything else replaced), so a preset holds only its differences. A file that
    extends itself, directly or through others, is an error naming the chain.
    """
    path = config_path(spec)
    chain = (*_chain, path.resolve())
    if path.resolve() in _chain:
        raise ConfigError("configs extend each other in a cycle: " + " -> ".join(str(p) for p in chain))
    data = load_yaml(path)
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str) or not parent.strip():
        raise ConfigError(f"{path}: extends: expected a config file name or a preset name, got {parent!r}")
    if parent.endswith(YAML_SUFFIXES):
        parent_spec: str | Path = path.parent / parent
        if not parent_spec.is_file():
            raise ConfigError(f"{path}: extends: file not found: {parent_spec}")
    elif preset_path(parent) is not None:
        parent_spec = preset_path(parent)
    else:
        raise ConfigError(f"{path}: extends: unknown preset '{parent}' (a file needs its .yaml suffix); "
                          f"presets: {', '.join(preset_names())}")
    return deep_merge(load_config_file(parent_spec, chain), data)


def parse_overrides(pairs: list[str]) -> dict[str, Any]:
    """Turn ``["algo=qmix", "env.n_arms=3"]`` into a nested dict; values are parsed as YAML scalars."""
    out: dict[str, Any] = {}
    for pair in pairs:
        if "=" not in pair:
            raise ConfigError(f"override '{pair}' is not of the form key=value")
        key, raw = pair.split("=", 1)
        try:
            value = yaml.safe_load(raw) if raw != "" else ""
        except yaml.YAMLError:
            value = raw
        if isinstance(value, str):  # YAML 1.1 reads 1e-9 (no dot) as a string: it is a number
            try:
                value = float(value) if value.strip().lower() not in ("nan", "inf", "-inf", "+inf",
                                                                       "infinity") else value
            except ValueError:
                pass
        node = out
        parts = key.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override '{pair}' conflicts with another override")
        node[parts[-1]] = value
    return out


def env_overrides(overrides: list[str], command: str) -> dict[str, Any]:
    """The ``env.<field>=value`` arguments of rollout, eval and record; any other key is a one-line error."""
    parsed = parse_overrides(list(overrides))
    other = sorted(set(parsed) - {"env"})
    if other:
        raise ConfigError(f"{command}: only env.<field>=value overrides apply to this command; got '{other[0]}'")
    return parsed.get("env", {})


def deep_merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    """Return ``base`` with ``update`` merged in recursively (neither input is modified). A mapping that
    names another ``task`` than the one it merges into replaces it whole: one task's fields do not apply
    to another's (a grid pursuit preset over the grid lift schedule takes none of lift's cargo keys)."""
    out = dict(base)
    for key, value in update.items():
        if (isinstance(value, dict) and isinstance(out.get(key), dict)
                and value.get("task", out[key].get("task")) == out[key].get("task")):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = value
    return out


#: where evaluation rows go (avgm_arms/loggers.py); csv is metrics.csv, always written
LOGGERS = ("csv", "tensorboard", "wandb", "mlflow")
DEFAULT_LOGGER = "csv,tensorboard"


def parse_logger(value: Any) -> str:
    """``"csv, wandb"`` or ``["csv", "wandb"]`` -> ``"csv,wandb"``; an unknown name, or a list without csv,
    is a ValueError (reported as ``train.logger``)."""
    names = value.split(",") if isinstance(value, str) else value
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ValueError(f"expected names separated by commas, from: {', '.join(LOGGERS)}")
    names = list(dict.fromkeys(n.strip() for n in names if n.strip()))
    bad = [n for n in names if n not in LOGGERS]
    if bad:
        raise ValueError(f"unknown logger '{bad[0]}'; valid loggers: {', '.join(LOGGERS)}")
    if "csv" not in names:
        raise ValueError("csv (metrics.csv, the run's own record that sweep, compare and --resume read) "
                         "cannot be left out; name the others beside it, e.g. csv,tensorboard,wandb")
    return ",".join(names)


class TrainSection(StrictModel):
    """How to collect, update, evaluate and save."""

    n_envs: int = Field(8, ge=1, description="environments stepped together (one batched forward per step)")
    batch_size: int = Field(32, ge=1, description="episodes per update (PyMARL practice; the paper says 100)")
    buffer_size: int = Field(2000, ge=1, description="replay capacity in episodes")
    updates_per_collect: int = Field(1, ge=0, description="updates after each collection of n_envs episodes")
    learning_starts: int = Field(32, ge=1, description="episodes in the buffer before updates begin")
    lr: float = Field(5e-4, gt=0, description="learning rate of every optimiser")
    optimizer: Literal["rmsprop", "adam"] = "rmsprop"
    rmsprop_alpha: float = Field(0.99, gt=0, lt=1)
    optim_eps: float = Field(1e-5, gt=0)
    gamma: float = Field(0.99, ge=0, le=1, description="discount")
    epsilon_start: float = Field(1.0, ge=0, le=1)
    epsilon_finish: float = Field(0.05, ge=0, le=1)
    epsilon_anneal_steps: int = Field(50_000, ge=1, description="env steps of the linear epsilon decay")
    target_update_interval: int = Field(200, ge=1, description="updates between hard target copies "
                                        "(the paper: every 200 episodes)")
    grad_norm_clip: float = Field(10.0, gt=0)
    double_q: bool = Field(True, description="value baselines pick the next action with the online net")
    eval_interval: int = Field(5_000, ge=1, description="env steps between greedy evaluations (metrics rows)")
    eval_episodes: int = Field(32, ge=1, description="greedy episodes per evaluation")
    checkpoint_interval: int = Field(20_000, ge=1, description="env steps between checkpoints")
    save_buffer: bool = Field(True, description="checkpoints hold the replay buffer (exact resume)")
    snapshots: int = Field(0, ge=0, le=1000, description="keep the learner's networks at step 0 and at this many "
                           "evenly spaced points of training, as snapshots/learner_<env_steps>.pt, for analyses "
                           "over training (tools/interpret_avgm.py --over-training); 0: off")
    record_every: int = Field(0, ge=0, description="record an evaluation episode every k evaluations (0: off)")
    progress: bool = Field(True, description="show a progress bar")
    physics_threads: int = Field(0, ge=0, description="threads that step the n_envs co-lift simulations "
                                 "together (0: every core this process may use); results do not depend on it")
    env_workers: Literal["auto"] | int = Field(
        0, description="worker processes the n_envs environments are split over, each stepping its share "
        "(0 or 1: all in this process, co-lift's physics on physics_threads; auto: one per core, at most n_envs); "
        "results do not depend on it")
    device: Literal["cpu", "cuda", "auto"] = Field(
        "cpu", description="where the learner's networks and updates run: cpu, cuda, or auto (cuda where torch "
        "sees a GPU); acting and exploration draws stay on the CPU generators, so a seed gives the same run up to "
        "floating-point noise")
    torch_threads: int = Field(1, ge=0, description="torch CPU threads (0: torch's default); "
                               "these small networks run fastest on one")
    logger: str = Field(DEFAULT_LOGGER, description="where evaluation rows go, names separated by commas: csv "
                        "(metrics.csv, always), tensorboard (tb/), wandb (offline, RUN/wandb; extra avgm-arms[wandb]), "
                        "mlflow (local file store RUN/mlruns; extra avgm-arms[mlflow])")
    async_collect: bool = Field(
        False, description="collect each round's episodes in a thread beside that round's updates, acting with the "
        "policy as it was before them (one round of policy lag, as actor-learner systems; a seed still gives one "
        "run); false: collect, then update on the buffer with the new episodes in it (the paper's loop)")


    @pydantic.field_validator("logger", mode="before")
    @classmethod
    def _logger(cls, v):
        return parse_logger(v)

    @pydantic.field_validator("env_workers", mode="before")
    @classmethod
    def _workers(cls, v):
        if v == "auto" or (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
            return v
        raise ValueError("expected 'auto' or an integer >= 0")


class ModelSection(StrictModel):
    """Network sizes shared by every algorithm."""

    hidden: int = Field(64, ge=2, description="agent networks' hidden size (the last layer is hidden/2)")
    rnn: bool = Field(False, description="a GRU over the history (tau_i) instead of the second layer")
    agent_id: bool = Field(False, description="append a one-hot agent id to the observation")
    mixer_embed: int = Field(32, ge=1, description="mixing network embedding")
    hypernet_embed: int = Field(64, ge=1, description="hypernetwork hidden size")
