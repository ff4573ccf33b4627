"""``--initial-state FILE``: where a run starts (the paper's experiments start in the air).

Example (the paper's §4.1 hover test, 20° misalignment in every axis)::

    position_ned_m: [0.0, 0.0, -10.0]
    attitude_e123_deg: [20.0, 20.0, 20.0]   # roll, pitch, yaw of body vs. level-north, E123
    airborne: true                          # rotors at the hover trim
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from .model.frames import dcm_br_from_e123, quat_from_dcm
from .model.schema import ConfigError, flag, from_mapping, param
from .plant import InitialState


@dataclass(frozen=True)
class InitialStateFile:
    position_ned_m: tuple = param("m", -1e5, 1e5, "CoM position, NED from home",
                                  default=(0.0, 0.0, 0.0), length=3)
    velocity_ned_m_s: tuple = param("m/s", -100.0, 100.0, "", default=(0.0, 0.0, 0.0),
                                    length=3)
    attitude_e123_deg: tuple = param("deg", -180.0, 180.0,
                                     "roll, pitch, yaw (the paper's E123 sequence) of the body "
                                     "relative to the level, north-pointing frame",
                                     default=(0.0, 0.0, 0.0), length=3)
    body_rates_rad_s: tuple = param("rad/s", -50.0, 50.0, "", default=(0.0, 0.0, 0.0), length=3)
    airborne: bool = flag("rotors at the hover trim (otherwise at rest)", default=True)
    soc: float = param("-", -1.0, 1.0, "battery state of charge; -1: the vehicle file's", default=-1.0)


def load_initial_state(path: str | Path) -> InitialState:
    source = str(path)
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise ConfigError(source, "<file>", f"cannot read: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(source, "<yaml>", f"not valid YAML: {exc}") from None
    return initial_state_from_mapping(data or {}, source)


def initial_state_from_mapping(data: dict, source: str = "<initial state>") -> InitialState:
    """The state an initial-state file's mapping describes (ConfigError names a bad key)."""
    return to_initial_state(from_mapping(InitialStateFile, data, source))


def to_initial_state(spec: InitialStateFile) -> InitialState:
    roll, pitch, yaw = (math.radians(a) for a in spec.attitude_e123_deg)
    R_ib = dcm_br_from_e123(roll, pitch, yaw).T
    return InitialState(p_ned=spec.position_ned_m, v_ned=spec.velocity_ned_m_s,
                        q_ned_b=tuple(quat_from_dcm(R_ib)), w_b=spec.body_rates_rad_s,
                        airborne=spec.airborne, soc=None if spec.soc < 0 else spec.soc)
