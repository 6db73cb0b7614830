"""The runtime configuration (``/etc/armor/armor.toml``), validated once at start.

Every table and key is optional and has the default shown in ``deploy/armor.toml``; a key
that is unknown, of the wrong type or out of range is refused with one sentence naming the
file, the table and the key, so a typo never silently falls back to a default on the robot.

Each table is a dataclass whose fields carry their own ranges and choices
(:func:`armor_runtime.core.settings.setting`), validated by one routine
(:func:`~armor_runtime.core.settings.table_from_dict`). The planning stages' tables live beside
the stage each configures (``PlannerConfig`` in ``planning.sampler``, ``PerceptionConfig`` in
``planning.perception``, ``RankerConfig``, ``SafetyConfig``, ``ExecutorConfig``,
``RecoveryConfig`` in theirs), so a stage and its settings change together and planning never
imports the service; they are re-exported here, as is ``InterfaceConfig`` (in ``links.udp``,
beside the link it configures). This module keeps the service's own tables (robot files,
ingest, loop), the checks across tables, and file-relative paths.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from armor_runtime.core.errors import InputError
from armor_runtime.core.settings import printable, setting, table_from_dict
from armor_runtime.core.tomlio import load_toml
from armor_runtime.links.udp import InterfaceConfig, address, endpoint, is_loopback, is_unix, parse_endpoint
from armor_runtime.planning.executor import ExecutorConfig
from armor_runtime.planning.perception import PerceptionConfig
from armor_runtime.planning.ranker import RankerConfig
from armor_runtime.planning.recovery import RecoveryConfig
from armor_runtime.planning.refine import RefineConfig
from armor_runtime.planning.safety import SafetyConfig
from armor_runtime.planning.sampler import PlannerConfig

__all__ = ["ExecutorConfig", "IngestConfig", "InterfaceConfig", "LoopConfig", "PerceptionConfig", "PlannerConfig",
           "RankerConfig", "RecoveryConfig", "RefineConfig", "RobotConfig", "RuntimeConfig", "SafetyConfig",
           "config_from_dict", "load_config", "parse_endpoint"]


@dataclass(frozen=True)
class RobotConfig:
    folder: str = ""  # a robot folder with its robot.toml (docs/robot.md); empty: the shipped GR1T2
    urdf: str = ""  # empty: the robot folder's URDF
    spheres: str = ""  # empty: the robot folder's sphere model
    constellation: str = ""  # empty: the robot folder's default constellation (GR1T2: the 40 ToF)


@dataclass(frozen=True)
class IngestConfig:
    ports: tuple[str, ...] = ()  # empty: discover boards by USB id
    board_map: str = ""  # TOML with a [board_map] table (docs/ingest.md); empty: trust board ids
    accept_status: tuple[int, ...] = (5, 9)
    wait_for_boards_s: float = setting(3.0, ge=0, le=600)


@dataclass(frozen=True)
class LoopConfig:
    rate_hz: float = setting(15.0, gt=0, le=1000)  # one tick per snapshot at the sensors' rate
    deadline_s: float = setting(0.0, ge=0, le=10)  # 0: one period; a tick slower than this holds
    status_path: str = "/run/armor/status.json"  # stage timings for 'armor doctor'; empty: none
    log_interval_s: float = setting(10.0, gt=0, le=3600)


@dataclass(frozen=True)
class RuntimeConfig:
    robot: RobotConfig = field(default_factory=RobotConfig)
    ingest: IngestConfig = field(default_factory=IngestConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    ranker: RankerConfig = field(default_factory=RankerConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    interface: InterfaceConfig = field(default_factory=InterfaceConfig)
    path: str = ""

    @property
    def deadline_s(self) -> float:
        return self.loop.deadline_s or 1.0 / self.loop.rate_hz


_TABLES = {f.name: f.default_factory for f in fields(RuntimeConfig) if f.name != "path"}


def config_from_dict(doc: dict, path: str = "<config>") -> RuntimeConfig:
    """Validate a parsed TOML document; ``path`` names it in errors."""
    unknown = sorted(set(doc) - set(_TABLES))
    if unknown:
        raise InputError(f"{path}: unknown table [{printable(unknown[0])}] (known: {', '.join(_TABLES)})")
    tables = {name: table_from_dict(cls, doc.get(name, {}), f"{path}: [{name}]") for name, cls in _TABLES.items()}
    _check_interface(path, tables["interface"])
    from armor_runtime.ingest.serial import check_port

    ports = tables["ingest"].ports
    for i, port in enumerate(ports):  # device paths or client URLs (docs/ingest.md, "Sources")
        check_port(port, f"{path}: [ingest] 'ports'")
        if port in ports[:i]:
            raise InputError(f"{path}: [ingest] 'ports': {port!r} is listed twice")
    _check_exposure(path, tables["interface"])
    if not tables["planner"].providers:
        raise InputError(f"{path}: [planner]: 'providers' must name at least one execution provider")
    return RuntimeConfig(**tables, path=path)


def _check_interface(path: str, iface: InterfaceConfig) -> None:
    """Both addresses well formed and of one kind: UDP (``HOST:PORT``, senders named by address)
    or a Unix socket (``unix:PATH``, senders named by user: links/unixsock.py)."""
    where = f"{path}: [interface]"
    for key in ("listen", "controller"):
        address(where, key, getattr(iface, key))
    unix = [is_unix(iface.listen), is_unix(iface.controller)]
    if unix[0] != unix[1]:
        raise InputError(f"{where}: 'listen' and 'controller' must both be unix:PATH or both HOST:PORT, got "
                         f"{iface.listen!r} and {iface.controller!r}")
    if unix[0] and iface.allow_from:
        raise InputError(f"{where}: 'allow_from' names network addresses; a unix: listen names who may command "
                         "with 'allow_users'")
    if not unix[0] and iface.allow_users:
        raise InputError(f"{where}: 'allow_users' needs a unix: listen (a UDP datagram does not say which user "
                         "sent it)")


def _check_exposure(path: str, iface: InterfaceConfig) -> None:
    """Listening beyond loopback without authentication lets anyone on that network command the
    robot: refused unless the file says so explicitly (docs/runtime.md, "Threat model")."""
    if is_unix(iface.listen):  # a file on this computer: nothing beyond it can reach it
        return
    host = endpoint(f"{path}: [interface]", "listen", iface.listen)[0]
    if not is_loopback(host) and not iface.auth_key_file and not iface.allow_unauthenticated:
        raise InputError(f"{path}: [interface] listen = {iface.listen!r} is beyond loopback and no auth_key_file is "
                         f"set, so anyone who can reach it could command the robot; set auth_key_file, or "
                         f"allow_unauthenticated = true on a trusted link (docs/runtime.md, 'Threat model')")


def load_config(path: str | Path) -> RuntimeConfig:
    """Load and validate ``path``; relative file names in it are taken relative to its folder."""
    path = Path(path)
    cfg = config_from_dict(load_toml(path), str(path))
    base = path.parent

    def rel(p: str) -> str:
        return str(base / p) if p and not Path(p).is_absolute() else p

    robot = replace(cfg.robot, folder=rel(cfg.robot.folder), urdf=rel(cfg.robot.urdf), spheres=rel(cfg.robot.spheres),
                    constellation=rel(cfg.robot.constellation))
    return replace(cfg, robot=robot, planner=replace(cfg.planner, model=rel(cfg.planner.model)),
                   ingest=replace(cfg.ingest, board_map=rel(cfg.ingest.board_map)),
                   interface=replace(cfg.interface, auth_key_file=rel(cfg.interface.auth_key_file)))
