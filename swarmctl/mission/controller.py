"""The ``controller:`` section: the controller kind, and any of its parameters, each read with the type its
parameter dataclass declares and within the physical range :data:`CONTROLLER_BOUNDS` gives it."""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from typing import TYPE_CHECKING, Any, Union

import yaml

from swarmctl.mission.model import MAX_SPEED_MPS, MAX_VERTICAL_SPEED_MPS
from swarmctl.mission.reader import ANY, Range, Reader, type_name

if TYPE_CHECKING:
    from swarmctl.control.law import ControllerParams

CONTROLLER_BOUNDS: dict[str, Range] = {
    # ADRC (swarmctl.control.adrc.AdrcParams)
    "r": Range(0.0, 20.0, low_open=True),  # m/s^2: TD acceleration; PX4 flies at most ~15 m/s^2 horizontally
    "h0": Range(0.0, 10.0, low_open=True),  # s: TD filter step
    "w0": Range(0.0, 200.0, low_open=True),  # rad/s: ESO bandwidth (the rate bounds it further: w0*dt < 2)
    "b": Range(0.1, 10.0),  # a velocity setpoint moves the position at about that velocity: b near 1
    "m": Range(0.0, 100.0, low_open=True),  # 1/s: NLSEF gain
    "alpha": Range(0.0, 1.0, low_open=True, high_open=True),
    "delta": Range(0.0, 10.0, low_open=True),  # m: fal linear zone
    "velocity_lag_s": Range(0.0, 5.0),  # s: the shaped velocity response; PX4's loop lags some 0.1-0.5 s
    "vel_p": Range(0.0, 50.0, low_open=True),  # 1/s: PX4 MPC_XY_VEL_P_ACC (0.6..5 in PX4), MPC_Z_VEL_P_ACC
    "vel_i": Range(0.0, 50.0),  # 1/s^2: PX4 MPC_XY_VEL_I_ACC, MPC_Z_VEL_I_ACC
    "vel_d": Range(0.0, 10.0),  # PX4 MPC_XY_VEL_D_ACC, MPC_Z_VEL_D_ACC
    "drag": Range(0.0, 20.0),  # 1/s: linear drag per unit mass of the airframe
    "attitude_tau_s": Range(0.0, 2.0, low_open=True),  # s: lag of the attitude (thrust) loop
    "delay_s": Range(0.0, 1.0),  # s: setpoint-to-telemetry delay
    # P and PID (swarmctl.control.baselines)
    "kp": Range(0.0, 100.0, low_open=True),  # 1/s
    "ki": Range(0.0, 100.0),  # 1/s^2
    "kd": Range(0.0, 100.0),  # dimensionless (m/s per m/s)
    "tracking_time_s": Range(0.0, 60.0, low_open=True),
    # every controller
    "u_max_xy": Range(0.0, MAX_SPEED_MPS, low_open=True),  # m/s: PX4 MPC_XY_VEL_MAX
    "u_max_z": Range(0.0, MAX_VERTICAL_SPEED_MPS, low_open=True),  # m/s: PX4 MPC_Z_VEL_MAX_UP
}
"""The physical range of every controller parameter a mission may set (per axis for per-axis gains)."""




class ControllerSection:
    """Reads ``controller:`` into the controller kind and its parameter dataclass, checked at the loop rate."""

    def __init__(self, reader: Reader) -> None:
        self.r = reader

    def parse(
        self, node: yaml.Node | None, rate_node: yaml.Node | None, rate_hz: float
    ) -> tuple[str, ControllerParams]:
        from swarmctl.control import law

        kinds = tuple(law.CONTROLLER_KINDS)
        kind = "adrc"
        # Any: the values are checked by the parameter dataclass itself, when it is built.
        overrides: dict[str, tuple[yaml.Node, Any]] = {}
        # The allowed keys depend on the kind, so read the kind first, then check the keys against it.
        if isinstance(node, yaml.MappingNode):
            for key_node, value_node in node.value:
                if isinstance(key_node, yaml.ScalarNode) and key_node.value == "kind":
                    kind = self.r.choice(value_node, "controller.kind", kinds, "a controller kind")
        defaults = law.default_params(kind)
        owner = type(defaults).__name__
        fields = {f.name: f for f in dataclasses.fields(defaults)}
        try:
            declared = typing.get_type_hints(type(defaults))
        except (
            NameError,
            TypeError,
        ):  # an annotation that cannot be resolved: fall back on the defaults' types
            declared = {}
        if node is not None:
            entries = self.r.mapping(
                node,
                "controller",
                ("kind", *fields),
                what=f"{{kind: {'|'.join(kinds)}, <parameter>: value, ...}}",
            )
            for key, entry in entries.items():
                if key != "kind":
                    value = self._param_value(
                        entry.value, f"controller.{key}", declared.get(key), getattr(defaults, key)
                    )
                    overrides[key] = (entry.value, value)
        # Apply each override alone first, so that a bad value is reported at its own line.
        for key, (value_node, value) in overrides.items():
            self.r.build(
                functools.partial(dataclasses.replace, defaults, **{key: value}),
                value_node,
                f"controller.{key}",
                owner,
            )
        where = node if node is not None else (rate_node if rate_node is not None else 1)
        params = self.r.build(
            lambda: dataclasses.replace(defaults, **{k: v for k, (_, v) in overrides.items()}),
            where,
            "controller",
            owner,
        )
        validate_for = getattr(params, "validate_for", None)
        if validate_for is not None:
            # An observer too fast for the loop rate diverges: the fix is either key, so point at the controller.
            self.r.build(
                lambda: validate_for(1.0 / rate_hz), where, f"controller at rate_hz {rate_hz:g}", owner
            )
        return kind, params

    def _param_value(self, node: yaml.Node, path: str, declared: object, default: object) -> object:
        """Read a controller parameter with the type its dataclass field declares (number, 3-list, bool, null)."""
        options = (
            typing.get_args(declared)
            if typing.get_origin(declared) in (Union, types.UnionType)
            else (declared,)
        )
        if declared is bool or isinstance(default, bool):
            return self.r.boolean(node, path)
        if type(None) in options and isinstance(node, yaml.ScalarNode) and self.r.scalar(node, path) is None:
            return None
        per_axis = isinstance(default, tuple) or any(
            option is tuple or typing.get_origin(option) is tuple for option in options
        )
        bounds = CONTROLLER_BOUNDS.get(path.removeprefix("controller."), ANY)
        if per_axis and isinstance(node, yaml.SequenceNode):
            return self.r.vector(node, path, 3, "north, east, down", bounds)
        if declared is int or (
            declared is None and isinstance(default, int) and not isinstance(default, bool)
        ):
            return self.r.integer(node, path, bounds)
        value = self.r.scalar(node, path)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            allowed = "a number or a list of 3 numbers [north, east, down]" if per_axis else "a number"
            self.r.fail(node, f"{path}: expected a number, got {type_name(node, value)}", allowed)
        return self.r.number(node, path, bounds)
