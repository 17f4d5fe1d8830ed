"""What every stage entry point shares: where configs live, and config -> typed objects."""

from __future__ import annotations

import functools
import logging
import os
import re
import sys
from pathlib import Path
from typing import Any, Callable

from omegaconf import DictConfig, OmegaConf

from lcew.config import from_mapping
from lcew.errors import CellFailed, ConfigError, LcewError
from lcew.pipeline.code_identity import code_hash
from lcew.pipeline.tracking import hash_paths, interruption, sigterm_unwinds, use_server

#: conf/ at the repository root (the package is installed in editable mode from src/)
CONF_DIR = str(Path(__file__).resolve().parents[3] / "conf")
HYDRA_VERSION = "1.3"
#: set in a cluster worker's cell (:mod:`lcew.pipeline.launchers`): an error travels back as
#: :class:`~lcew.errors.CellFailed` for the launching process to print, instead of exiting
REMOTE_CELL_ENV = "LCEW_REMOTE_CELL"


def stage_main(config_name: str) -> Callable:
    """``@hydra.main`` of a stage, with the error rule of every lcew command: a value that is
    required but not set, or any :class:`~lcew.errors.LcewError` (bad config, bad input,
    missing upstream output, SUMO failure), ends the command with one line on stderr and exit
    status 2, no traceback (``LCEW_TRACEBACK=1`` in the environment shows it). Validation runs
    before outputs or MLflow runs are touched, so nothing is left behind. Ctrl-C (SIGINT) and
    SIGTERM end it with one line and 128 + the signal's number (130, 143), in a single run and
    in the parent of a multirun alike; outputs are atomic, so nothing half-written is kept."""
    import hydra

    def stopped(exc: BaseException) -> SystemExit:
        sig = interruption(exc)
        _log_to_files(config_name, sig)
        print(
            f"{config_name}: {sig}; nothing half-written is kept (outputs are replaced only when "
            "complete): run the same command again to resume",
            file=sys.stderr,
            flush=True,
        )
        return SystemExit(sig.code)

    def decorate(task: Callable[[DictConfig], Any]) -> Callable:
        @functools.wraps(task)
        def guarded(cfg: DictConfig) -> Any:
            try:
                missing = sorted(OmegaConf.missing_keys(cfg))
                if missing:
                    raise ConfigError(
                        missing[0], f"is required but not set: add {missing[0]}=... on the command line"
                    )
                use_server(cfg.get("tracking", {}).get("uri"))
                with sigterm_unwinds():
                    return task(cfg)
            except LcewError as exc:
                if os.environ.get("LCEW_TRACEBACK", "") not in ("", "0"):
                    raise
                _log_to_files(task.__module__, exc)
                if os.environ.get(REMOTE_CELL_ENV):
                    raise CellFailed(str(exc)) from None
                print(f"error: {exc}", file=sys.stderr, flush=True)
                raise SystemExit(2) from None

        app = hydra.main(version_base=HYDRA_VERSION, config_path=CONF_DIR, config_name=config_name)(guarded)

        @functools.wraps(task)
        def command(*args, **kwargs) -> Any:
            try:
                if not args and not kwargs:  # from the command line: its overrides, checked
                    unknown_override(config_name, sys.argv[1:])
            except ConfigError as exc:
                print(f"error: {exc}", file=sys.stderr, flush=True)
                raise SystemExit(2) from None
            _quiet_resource_tracker()
            try:
                with sigterm_unwinds():
                    return app(*args, **kwargs)
            except BaseException as exc:
                if interruption(exc) is None or os.environ.get("LCEW_TRACEBACK", "") not in ("", "0"):
                    raise
                raise stopped(exc) from None

        return command

    return decorate


def _quiet_resource_tracker() -> None:
    """A multirun stopped by a signal leaves its joblib workers' semaphores to Python's
    resource tracker, a process of its own that cleans them up and warns about each on stderr
    after the one-line message; the filter travels to it (and to the workers) in the
    environment."""
    quiet = "ignore:resource_tracker:UserWarning"
    current = os.environ.get("PYTHONWARNINGS", "")
    if quiet not in current:
        os.environ["PYTHONWARNINGS"] = f"{current},{quiet}" if current else quiet


#: keys whose children are free (passed on, checked where they are used): Lightning's Trainer
#: arguments (``lcew.pipeline.train.check_trainer_keys``), tune's search space, Hydra's own
FREE_KEYS = ("hydra", "trainer", "search_space")


def unknown_override(config_name: str, argv: list[str]) -> None:
    """A command-line override that names no setting of the stage — a plain typo
    (``horizn=20``: Hydra's six-line message) or an added key (``+foo=1``: silently accepted,
    and part of a cell's identity) — as one :class:`ConfigError` naming the nearest settings.
    Anything this check cannot judge (flags, syntax errors) is left to Hydra."""
    import difflib

    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.core.override_parser.types import OverrideType

    if any(a.startswith("-") and a not in ("-m", "--multirun") for a in argv):
        return  # --help, --cfg job, ...: Hydra's business
    try:
        parsed = OverridesParser.create().parse_overrides([a for a in argv if not a.startswith("-")])
    except Exception:
        return
    group = lambda o: (Path(CONF_DIR) / o.key_or_group).is_dir()  # noqa: E731
    choices = []
    for o in parsed:
        if group(o) and not o.key_or_group.startswith("hydra"):
            value = (
                next(iter(o.sweep_string_iterator()))
                if o.is_sweep_override()
                else o.get_value_element_as_str()
            )
            choices.append(f"{o.key_or_group}={value}")
    try:
        base = compose_stage(config_name, choices)
    except Exception:
        return
    known = _dotted_keys(OmegaConf.to_container(base, resolve=False))
    deleted = {o.key_or_group for o in parsed if o.type == OverrideType.DEL}
    for o in parsed:
        key = o.key_or_group
        if (
            group(o)
            or re.split(r"[./]", key)[0] in FREE_KEYS
            or o.type in (OverrideType.DEL, OverrideType.FORCE_ADD)
        ):
            continue
        if o.type == OverrideType.ADD and (key in deleted or key.split(".")[0] in deleted):
            continue  # ~key then +key: a replacement
        if o.type == OverrideType.CHANGE and key in known:
            continue
        near = difflib.get_close_matches(key, sorted(known), n=3, cutoff=0.6)
        hint = f"did you mean {', '.join(near)}?" if near else f"see `python -m lcew.{config_name} --cfg job`"
        what = "adds" if o.type == OverrideType.ADD else "sets"
        raise ConfigError(key, f"{what} a setting that `{config_name}` does not have; {hint}")


def _dotted_keys(tree: Any, prefix: str = "") -> set[str]:
    keys = set()
    if isinstance(tree, dict):
        for k, v in tree.items():
            keys.add(prefix + str(k))
            keys |= _dotted_keys(v, f"{prefix}{k}.")
    return keys


def _log_to_files(name: str, exc: Exception) -> None:
    """The error into the job's log file (Hydra's), not a second time onto the console."""
    record = logging.LogRecord(name, logging.ERROR, __file__, 0, "%s", (exc,), None)
    for handler in logging.getLogger().handlers:
        if isinstance(handler, logging.FileHandler):
            handler.handle(record)


def compose_stage(config_name: str, overrides: list[str], return_hydra_config: bool = False) -> DictConfig:
    """Another stage's config, composed from conf/ — inside a running Hydra app (``tune``'s
    trials) with the app's GlobalHydra, outside one (tests, notebooks) with a fresh one."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    kwargs = dict(config_name=config_name, overrides=overrides, return_hydra_config=return_hydra_config)
    if GlobalHydra.instance().is_initialized():
        return compose(**kwargs)
    with initialize_config_dir(config_dir=CONF_DIR, version_base=HYDRA_VERSION):
        return compose(**kwargs)


@functools.lru_cache(maxsize=64)
def _composed_node(stage: str, key: str, overrides: tuple[str, ...]) -> dict:
    return resolved(compose_stage(stage, list(overrides)))[key]


def composed(cls: type, stage: str, key: str, *overrides: str):
    """Typed config ``cls`` from ``key`` of stage config ``stage`` as conf/ composes it (with
    Hydra ``overrides``): another stage's settings, read from the one place they are kept."""
    return from_mapping(cls, _composed_node(stage, key, overrides), key)


def resolved(cfg: DictConfig) -> dict[str, Any]:
    """The config as plain containers, interpolations resolved (what MLflow logs)."""
    return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]


#: config keys that do not change a cell's result (output only, parallelism, where runs go)
VOLATILE_KEYS = ("progress", "threads", "n_jobs", "tracking", "resume")


def cell_identity(plain: dict, entry: str, inputs: tuple = ()) -> dict:
    """What a finished grid cell was computed from: its config (less :data:`VOLATILE_KEYS`),
    the sources its command ``entry`` imports (:func:`lcew.pipeline.code_identity.code_hash`: an edit
    to code the cell does not run, Table 3's say, keeps it), and the content of its input
    files. A cell whose stored identity equals this is complete and is not computed again; any
    change to one of them recomputes it (DVC then reruns the grid stage, which skips the
    others)."""

    return {
        "config": {k: v for k, v in plain.items() if k not in VOLATILE_KEYS},
        "code": code_hash(entry),
        "inputs": hash_paths(*inputs) if inputs else None,
    }


def experiment_name(cfg: DictConfig, stage: str) -> str:
    return f"{cfg.tracking.experiment_prefix}/{stage}"
