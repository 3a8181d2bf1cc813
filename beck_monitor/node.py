"""The ROS 2 node: thrust and payload messages in, stability margin, state and diagnostics out.

A thin adapter around ``beck_monitor.assessment``: it converts messages and parameters to a
Vehicle, asks the engine for an Assessment whenever the configuration changes, and turns the
Assessment and the latest thrust into messages. Nothing here knows any mechanics.

Timing. A configuration change (payload message, parameter) runs only the engine's fast path
(``assess(..., windows=False)``: the search stops at the first instability) and publishes the
new critical thrust, margin and state at once. The rest is deferred to the diagnostics timer
and done once per configuration, and only for one that has held for a whole diagnostics period
(a payload streaming new values never pays for it): the windows beyond the first instability
(``Assessment.with_windows``) and the sensitivities of the critical thrust
(``beck_monitor.sensitivity``, several critical-load searches). The service computes either on
demand when the timer has not yet.

The node is single-threaded, and the executor takes one message per subscription per pass, so
a payload stream as fast as the rebuild would leave thrust one message per rebuild. Hence:
payload topics keep only their newest message (a rebuild always answers the latest payload);
a payload rebuild starts at most once per its own duration (the executor spends at most half
its time rebuilding; the payload waits on a steady-clock timer meanwhile, newest value wins);
and the thrust queue holds what arrives during a rebuild or the sensitivities.

Topics (relative, so they can be remapped):

- subscribed best effort and volatile like ``qos_profile_sensor_data`` (any publisher
  matches), with the depths explained below: ``thrust`` (std_msgs/Float64, N, negative is
  tension), ``payload`` (geometry_msgs/Inertia: ``m`` kg, ``com.x`` m from the clamped end,
  ``iyy`` kg m^2), ``payload_mass`` and ``payload_position`` (std_msgs/Float64, kg and m);
- published RELIABLE + TRANSIENT_LOCAL, depth 1: ``stability_margin`` (Float64,
  1 - thrust / critical thrust), ``stability_state`` (String: stable, flutter, divergence or
  unknown), ``critical_thrust`` (Float64, N);
- ``/diagnostics`` (diagnostic_msgs/DiagnosticArray), status ``beck_monitor: stability``.

Service ``~/critical_load`` (std_srvs/Trigger) answers the full assessment as JSON, with its
``sensitivity`` (``Sensitivity.to_dict()``); its ``state`` is what ``stability_state`` says
(``unknown`` without a fresh thrust), ``thrust_n`` and ``thrust_age_s`` are null before any.

The state is ``unknown`` too for a thrust beyond the searched range (the thrust of
``model.p_max``), with diagnostics warning to raise ``model.p_max``.

Failures. No exception leaves a callback. An engine failure (a rebuild, the state at a thrust,
the windows, the sensitivities) is logged (throttled) and counted (``engine_errors``); the last
good model, settings and state keep running and diagnostics report ERROR with the reason until
the failure is resolved. A parameter change whose rebuild fails stays stored in ROS but is not
applied. Parameter values that ROS itself rejects (type, range) are counted and logged as well.
"""

from __future__ import annotations

import functools
import math
import time
from typing import Any, Callable, NamedTuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Inertia
from rcl_interfaces.msg import (
    FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult)
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy, HistoryPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy)
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from beck_monitor import params, strict_json
from beck_monitor.assessment import assess, Assessment
from beck_monitor.sensitivity import Derivative, sensitivities, Sensitivity
from beck_monitor.stability import State
from beck_monitor.vehicle import Vehicle

STATUS_NAME = f'{params.NODE_NAME}: stability'
UNKNOWN = 'unknown'

# Latched state outputs: a late subscriber (a dashboard, a logger) sees the current value at once.
STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

# Thrust arriving while the executor is busy (a rebuild about 1 ms, the window search about
# 10 ms and the sensitivities about 0.1 s once per configuration) waits here instead of being
# dropped: 0.2 s of a 1 kHz stream.
THRUST_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=200,
    reliability=qos_profile_sensor_data.reliability,
    durability=qos_profile_sensor_data.durability)

# Payload values are absolute, so only the newest matters: a rebuild never answers a payload
# that a later message has already replaced (best effort and volatile like sensor data, so any
# publisher matches).
PAYLOAD_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=qos_profile_sensor_data.reliability,
    durability=qos_profile_sensor_data.durability)

# rclpy's default QoS-event handlers warn of a peer with incompatible QoS or type. These
# readers (best effort, volatile) accept every writer and these writers (reliable, transient
# local) satisfy every reader, and a mistyped peer is reported by the peer too; but each
# handler is a waitable the executor adds to every wait, which at 1 kHz thrust cost about 40 %
# of the node's CPU (bench/latency.py).
_NO_PUBLISHER_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)
_NO_SUBSCRIPTION_EVENTS = SubscriptionEventCallbacks(use_default_callbacks=False)

SENSITIVITY_KEYS = ('d_critical_thrust_d_payload_mass', 'd_critical_thrust_d_payload_position',
                    'd_critical_thrust_d_support_stiffness')

# Parameters whose change needs a new Assessment; monitor.* only changes how results are shown.
_MODEL_PREFIXES = ('vehicle.', 'payload.', 'support.', 'model.')


def parameter_descriptor(spec: params.ParameterSpec) -> ParameterDescriptor:
    """The ROS descriptor of one entry of ``params.PARAMETERS``: description with unit, range.

    Parameters
    ----------
    spec : params.ParameterSpec
        The parameter.

    Returns
    -------
    ParameterDescriptor
        Description ending in the unit, and a FloatingPointRange or IntegerRange when the spec
        has bounds.
    """
    unit = spec.unit
    if not unit and spec.kind is float:
        unit = 'dimensionless'
    elif not unit and spec.kind is int:
        unit = 'count'
    descriptor = ParameterDescriptor(
        description=f'{spec.description} ({unit})' if unit else spec.description)
    if spec.low is None and spec.high is None:
        return descriptor
    low = -math.inf if spec.low is None else spec.low
    high = math.inf if spec.high is None else spec.high
    if spec.kind is float:
        descriptor.floating_point_range = [
            FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    elif spec.kind is int:
        descriptor.integer_range = [
            IntegerRange(from_value=int(low), to_value=int(high), step=1)]
    descriptor.additional_constraints = f'{low:g} to {high:g} {spec.unit}'.rstrip()
    return descriptor


def _number(value: float | None, digits: int = 6) -> str:
    return 'none' if value is None else f'{value:.{digits}g}'


def _kilonewtons(thrust: float) -> str:
    return f'{thrust / 1e3:.2f} kN'


def _derivative(derivative: Derivative) -> str:
    if derivative.value is None:
        return f'none ({derivative.reason})'
    return _number(derivative.value)


def _sentence(text: str) -> str:
    return text[:1].upper() + text[1:]


def _as_declared(spec: params.ParameterSpec, parameter: Parameter) -> Parameter:
    """An integer for a double parameter as the double meant (`-p vehicle.length:=7`)."""
    if spec.kind is float and parameter.type_ is Parameter.Type.INTEGER:
        return Parameter(parameter.name, Parameter.Type.DOUBLE, float(parameter.value))
    return parameter


class _Reading(NamedTuple):
    """The engine's answer at one thrust: state (None beyond the searched range) and margin."""

    state: State | None
    margin: float
    searched_thrust: float  # the thrust of p_max, N


def _read(a: Assessment, thrust: float) -> _Reading:
    state = a.state_at(thrust) if a.covers(thrust) else None
    return _Reading(state, float(a.margin(thrust)), a.searched_thrust)


class StabilityMonitor(Node):
    """Publishes the stability margin and state of the hull at the measured thrust.

    Parameters
    ----------
    **kwargs
        Forwarded to ``rclpy.node.Node`` (``context``, ``parameter_overrides``, ``namespace``).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(params.NODE_NAME, **kwargs)
        self._assessment: Assessment | None = None
        # Counts configurations: the key of everything computed once per configuration.
        self._generation = 0
        # The generation at the previous diagnostics tick: equal means it held for a period.
        self._generation_at_tick: int | None = None
        self._sensitivity: tuple[int, Sensitivity | str] | None = None
        # The generation whose windows failed: the timer does not retry it every tick.
        self._windows_failed: int | None = None
        # state_at beyond the critical thrust is an eigenproblem; repeated thrusts reuse it, and
        # a failure (a str, the reason) is counted once per assessment and thrust.
        self._reading_cache: tuple[Assessment, float, _Reading | str] | None = None
        self._rebuild_seconds: float | None = None
        self._settings = params.ModelSettings()
        self._model_error: str | None = None
        # The payload last reported on a topic (mass, position, rotary inertia); None while the
        # parameters' payload holds. Ahead of the model while a payload rebuild is deferred.
        self._payload_override: tuple[float, float, float] | None = None
        # Steady time (s) before which a payload rebuild waits (see the module docstring).
        self._next_rebuild = 0.0
        self._thrust: float | None = None
        self._thrust_stamp = None
        self._rebuilds = 0
        self._thrust_messages = 0
        self._rejected = {'thrust': 0, 'payload': 0, 'parameters': 0}
        # Parameters that failed their check in the pre-set hook of the current set call
        # (counted there; ROS or the on-set validation rejects them).
        self._failed_check: set[str] = set()
        self._engine_errors = 0
        self._last_engine_error: str | None = None
        self._error_logged: dict[str, float] = {}  # monotonic time each failure last logged
        # Failed rebuilds by what asked for them ('parameters', 'payload'), while the previous
        # model keeps running; and the callback that last raised, with why.
        self._rebuild_errors: dict[str, str] = {}
        self._callback_error: tuple[str, str] | None = None
        # What stability_state last said, and (state, level, faults, why the engine fails at
        # the thrust) at the last diagnostics.
        self._published_state: str | None = None
        self._last_published: tuple[str, int, tuple[str, ...], str | None] | None = None

        startup_errors = self._declare_parameters()

        def publisher(kind: Any, topic: str, qos: QoSProfile | int) -> Any:
            return self.create_publisher(kind, topic, qos, event_callbacks=_NO_PUBLISHER_EVENTS)

        def subscribe(kind: Any, topic: str, callback: Any, qos: QoSProfile) -> None:
            self.create_subscription(
                kind, topic, self._guarded(f'{topic} message', callback), qos,
                event_callbacks=_NO_SUBSCRIPTION_EVENTS)

        self._margin_pub = publisher(Float64, 'stability_margin', STATE_QOS)
        self._state_pub = publisher(String, 'stability_state', STATE_QOS)
        self._critical_pub = publisher(Float64, 'critical_thrust', STATE_QOS)
        # diagnostic_updater's convention: absolute topic, reliable, volatile, depth 1. Its
        # readers may ask for more than volatile, so it keeps rclpy's warnings.
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 1)

        subscribe(Float64, 'thrust', self._on_thrust, THRUST_QOS)
        subscribe(Inertia, 'payload', self._on_payload, PAYLOAD_QOS)
        subscribe(Float64, 'payload_mass', self._on_payload_mass, PAYLOAD_QOS)
        subscribe(Float64, 'payload_position', self._on_payload_position, PAYLOAD_QOS)
        self.create_service(Trigger, '~/critical_load', self._on_critical_load)

        self._diagnostics_timer = None
        self._stale_timer = None
        self._restart_timers()
        # One-shot (reset when a payload rebuild is deferred); steady, as it paces CPU time.
        self._rebuild_timer = self.create_timer(
            1.0, self._guarded('payload rebuild', self._on_rebuild_timer),
            clock=Clock(clock_type=ClockType.STEADY_TIME), autostart=False)

        # Registered after declaration so the callbacks see only runtime changes.
        self.add_pre_set_parameters_callback(self._pre_set_parameters)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(
            self._guarded('parameter change', self._post_set_parameters))

        self._start(startup_errors)

    # Parameters -----------------------------------------------------------------------------

    def _declare_parameters(self) -> list[str]:
        errors = []
        for spec in params.PARAMETERS:
            # `-p vehicle.length:=7` or `length: 7` in YAML: the double meant, as at runtime.
            override = self._parameter_overrides.get(spec.name)
            if override is not None:
                self._parameter_overrides[spec.name] = _as_declared(spec, override)
            try:
                self.declare_parameter(spec.name, spec.default, parameter_descriptor(spec))
            except (InvalidParameterTypeException, InvalidParameterValueException) as error:
                # Keep running on the default so the parameter can still be set at runtime;
                # the model stays off until the whole set is valid.
                self.declare_parameter(
                    spec.name, spec.default, parameter_descriptor(spec), ignore_override=True)
                errors.append(str(error))
        return errors

    def _parameter_values(self) -> dict[str, Any]:
        return {spec.name: self.get_parameter(spec.name).value for spec in params.PARAMETERS}

    def _candidate(self, values: dict[str, Any], payload_set: bool) -> tuple[
            dict[str, Any], Vehicle]:
        """Validate a full parameter set; return it with the vehicle it describes.

        The payload last received on a topic stays in force unless a payload.* parameter is
        being set. Raises ValueError naming what is wrong.
        """
        values = params.validate(values)
        vehicle = params.vehicle_from(values)
        if self._payload_override is not None and not payload_set:
            mass, position, rotary_inertia = self._payload_override
            vehicle = vehicle.with_payload(mass, position, rotary_inertia)
        return values, vehicle

    def _start(self, errors: list[str]) -> None:
        values = self._parameter_values()
        if not errors:
            try:
                values, vehicle = self._candidate(values, payload_set=True)
            except ValueError as error:
                errors.append(str(error))
        if errors:
            self._model_error = '; '.join(errors)
            self.get_logger().error(
                f'invalid parameters, running without a model until they are corrected: '
                f'{self._model_error}')
            self._publish_state(force=True)
            return
        if not self._rebuild(vehicle, params.model_settings_from(values), 'parameters'):
            self._publish_state(force=True)
            return
        a = self._assessment
        mode = 'none' if a.mode is None else a.mode.value
        frequency = '' if a.flutter_frequency_hz is None else f', {a.flutter_frequency_hz:.3g} Hz'
        self.get_logger().info(
            f'beck_monitor ready: critical thrust {a.critical_thrust:.1f} N ({mode}{frequency}), '
            f'payload {vehicle.payload_mass:g} kg at {vehicle.payload_position:g} m, '
            f'model built in {1e3 * self._rebuild_seconds:.1f} ms')

    def _pre_set_parameters(self, parameters: list[Parameter]) -> list[Parameter]:
        # `ros2 param set ... vehicle.length 7` arrives as an integer; take it as the double
        # the user meant rather than failing on the type. Then check each value, so that what
        # ROS rejects itself (type, range) is counted and logged like every other rejection.
        self._failed_check = set()
        result = []
        for parameter in parameters:
            spec = params.SPECS.get(parameter.name)
            if spec is not None:
                try:
                    parameter = _as_declared(spec, parameter)
                    self._check_parameter(spec, parameter)
                except Exception as error:  # noqa: B902 - ROS or on-set rejects it
                    self._failed_check.add(parameter.name)
                    self._rejected['parameters'] += 1
                    self.get_logger().warn(
                        f'parameter change rejected, the current model keeps running: {error}',
                        throttle_duration_sec=1.0)
            result.append(parameter)
        return result

    @staticmethod
    def _check_parameter(spec: params.ParameterSpec, parameter: Parameter) -> None:
        """Raise ValueError naming the problem unless ``parameter`` fits ``spec`` (and ROS)."""
        spec.check(parameter.value)
        # spec.check accepts 2.0 for an integer; the declared type does not.
        declared = Parameter.Type.from_parameter_value(spec.default)
        if parameter.type_ is not declared:
            raise ValueError(f'{spec.name} must be of type {declared.name.lower()}, got '
                             f'{parameter.value!r}')

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        # Only validates: applying happens in _post_set_parameters once ROS has stored them.
        owned = {p.name: p.value for p in parameters if p.name in params.SPECS}
        if not owned:
            return SetParametersResult(successful=True)
        values = self._parameter_values()
        values.update(owned)
        try:
            self._candidate(values, payload_set=any(n.startswith('payload.') for n in owned))
        except Exception as error:  # noqa: B902 - a ValueError naming it, or anything else
            if not self._failed_check & set(owned):  # else counted in the pre-set hook
                self._rejected['parameters'] += 1
            reason = f'rejected, the current model keeps running: {error}'
            self.get_logger().warn(f'parameter change {owned} {reason}',
                                   throttle_duration_sec=1.0)
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, parameters: list[Parameter]) -> None:
        names = {p.name for p in parameters if p.name in params.SPECS}
        if not names:
            return
        if names & {'monitor.diagnostics_period', 'monitor.stale_timeout'}:
            self._restart_timers()
        if any(name.startswith(_MODEL_PREFIXES) for name in names) or self._assessment is None:
            payload_set = any(name.startswith('payload.') for name in names)
            override = self._payload_override
            if payload_set:
                self._payload_override = None
            try:
                values, vehicle = self._candidate(self._parameter_values(), payload_set)
            except ValueError as error:  # on-set accepted it, so only a race could get here
                self._payload_override = override
                self.get_logger().error(f'parameters became invalid: {error}')
                return
            self._rebuild_timer.cancel()  # the rebuild below takes any deferred payload too
            if not self._rebuild(vehicle, params.model_settings_from(values), 'parameters'):
                # The previous model, settings and payload keep running (see diagnostics),
                # and a payload rebuild that was waiting still comes.
                self._payload_override = override
                if (self._assessment is not None
                        and self._payload_vehicle() != self._assessment.vehicle):
                    self._rebuild_timer.reset()
        self._publish_state()

    def _restart_timers(self) -> None:
        for timer in (self._diagnostics_timer, self._stale_timer):
            if timer is not None:
                self.destroy_timer(timer)
        period = self.get_parameter('monitor.diagnostics_period').value
        timeout = self.get_parameter('monitor.stale_timeout').value
        self._diagnostics_timer = self.create_timer(
            period, self._guarded('diagnostics', self._on_diagnostics_timer))
        # Checked a few times per timeout so 'unknown' follows within a fraction of it.
        self._stale_timer = self.create_timer(
            min(0.1, max(0.01, timeout / 4.0)), self._guarded('stale check', self._publish_state))

    # Engine ---------------------------------------------------------------------------------

    def _guarded(self, what: str, callback: Callable[..., None]) -> Callable[..., None]:
        """``callback`` for ROS: whatever it raises is logged, counted and diagnosed."""
        @functools.wraps(callback)
        def run(*args: Any) -> None:
            try:
                callback(*args)
            except Exception as error:  # noqa: B902 - no exception may leave a callback
                self._callback_error = (what, self._engine_failed(what, error))
                try:
                    self._publish_diagnostics()
                except Exception:  # noqa: B902 - logged above already
                    pass
            else:
                if self._callback_error is not None and self._callback_error[0] == what:
                    self._callback_error = None
        return run

    def _engine_failed(self, what: str, error: Exception) -> str:
        """Count and log (throttled) a failure; return the reason diagnostics give."""
        reason = f'{what} failed: {type(error).__name__}: {error}'
        self._engine_errors += 1
        self._last_engine_error = reason
        # Throttled per kind of failure (rclpy's throttle is per call site: this one).
        now = time.monotonic()
        if now >= self._error_logged.get(what, -math.inf) + 5.0:
            self._error_logged[what] = now
            self.get_logger().error(reason)
        return reason

    def _rebuild(self, vehicle: Vehicle, settings: params.ModelSettings | None = None,
                 source: str = 'payload') -> bool:
        """Assess ``vehicle`` with ``settings`` (default: the current ones) and commit both.

        On failure the previous model and settings keep running, and diagnostics say so until
        a rebuild for the same ``source`` ('parameters' or 'payload') succeeds.
        """
        settings = self._settings if settings is None else settings
        try:
            assessment = assess(vehicle, settings, windows=False)
        except Exception as error:  # noqa: B902 - a failed rebuild must not take the node down
            reason = self._engine_failed(f'model rebuild for the new {source}', error)
            self._rebuild_errors[source] = reason
            if self._assessment is None:
                self._model_error = reason
            return False
        # Rebuilt from the parameters, the model also carries the newest payload.
        for cleared in (source, 'payload'):
            self._rebuild_errors.pop(cleared, None)
        self._model_error = None
        self._settings = settings
        self._assessment = assessment
        self._generation += 1
        self._rebuilds += 1
        self._rebuild_seconds = assessment.build_seconds
        self._next_rebuild = time.monotonic() + assessment.build_seconds
        self._publish(self._critical_pub, Float64(data=float(assessment.critical_thrust)))
        self._publish_state(force=True)
        return True

    def _complete(self) -> Assessment:
        """The current assessment with every window, computed once per configuration."""
        fast = self._assessment
        if not fast.complete:
            self._assessment = fast.with_windows()
            # The full search may place the first boundary elsewhere within its tolerance;
            # the outputs then follow the assessment the service and diagnostics report.
            if self._assessment.critical_thrust != fast.critical_thrust:
                self._publish(self._critical_pub,
                              Float64(data=float(self._assessment.critical_thrust)))
                self._publish_state(force=True)
        return self._assessment

    def _current_sensitivity(self) -> Sensitivity | str | None:
        """The sensitivities of the current configuration (a str: why they failed), if known."""
        if self._sensitivity is None or self._sensitivity[0] != self._generation:
            return None
        return self._sensitivity[1]

    def _compute_sensitivity(self) -> Sensitivity | str:
        known = self._current_sensitivity()
        if known is not None:
            return known
        try:
            answer: Sensitivity | str = sensitivities(self._assessment.vehicle, self._settings)
        except Exception as error:  # noqa: B902 - diagnostics must not take the node down
            answer = self._engine_failed('sensitivities', error)
        self._sensitivity = (self._generation, answer)
        return answer

    def _on_diagnostics_timer(self) -> None:
        # The deferred work runs only for a configuration that held since the previous tick.
        if self._assessment is not None and self._generation == self._generation_at_tick:
            if self._windows_failed != self._generation:
                try:
                    self._complete()
                except Exception as error:  # noqa: B902 - the fast-path result stays valid
                    self._windows_failed = self._generation
                    self._engine_failed('stability windows', error)
            self._compute_sensitivity()
        self._generation_at_tick = self._generation
        self._publish_diagnostics()

    # Inputs ---------------------------------------------------------------------------------

    def _on_thrust(self, msg: Float64) -> None:
        if not math.isfinite(msg.data):
            self._rejected['thrust'] += 1
            self.get_logger().warn(
                f'rejected thrust message: thrust {msg.data!r} N is not finite',
                throttle_duration_sec=1.0)
            return
        self._thrust = msg.data
        self._thrust_stamp = self.get_clock().now()
        self._thrust_messages += 1
        self._publish_state(force=True)

    def _on_payload(self, msg: Inertia) -> None:
        self._update_payload(mass=msg.m, position=msg.com.x, rotary_inertia=msg.iyy)

    def _on_payload_mass(self, msg: Float64) -> None:
        self._update_payload(mass=msg.data)

    def _on_payload_position(self, msg: Float64) -> None:
        self._update_payload(position=msg.data)

    def _update_payload(self, **payload: float) -> None:
        if self._assessment is None:
            self.get_logger().warn(
                'payload message ignored: no valid model to apply it to',
                throttle_duration_sec=1.0)
            return
        # The newest payload, which a deferred rebuild has not yet applied to the model.
        current = self._payload_vehicle()
        try:
            vehicle = current.with_payload(**payload)
        except ValueError as error:
            self._rejected['payload'] += 1
            # Vehicle names its fields (payload_position); say it in words.
            self.get_logger().warn(
                f'rejected payload message: {str(error).replace("_", " ")}',
                throttle_duration_sec=1.0)
            return
        new = (vehicle.payload_mass, vehicle.payload_position, vehicle.payload_rotary_inertia)
        old = (current.payload_mass, current.payload_position, current.payload_rotary_inertia)
        if new == old:
            return
        self._payload_override = new
        wait = self._next_rebuild - time.monotonic()
        if wait <= 0.0:
            self._rebuild_timer.cancel()
            self._rebuild(vehicle)
        elif self._rebuild_timer.is_canceled():
            self._rebuild_timer.timer_period_ns = int(wait * 1e9)
            self._rebuild_timer.reset()

    def _payload_vehicle(self) -> Vehicle:
        """The model's vehicle carrying the newest payload received."""
        vehicle = self._assessment.vehicle
        if self._payload_override is None:
            return vehicle
        mass, position, rotary_inertia = self._payload_override
        return vehicle.with_payload(mass, position, rotary_inertia)

    def _on_rebuild_timer(self) -> None:
        self._rebuild_timer.cancel()
        vehicle = self._payload_vehicle()
        if vehicle != self._assessment.vehicle:
            self._rebuild(vehicle)

    # Outputs --------------------------------------------------------------------------------

    def _publish(self, publisher: Any, msg: Any) -> None:
        # Ctrl-C shuts the context down from the signal handler, possibly in the middle of a
        # callback (the window search takes milliseconds); publishing after that would raise.
        if self.context.ok():
            publisher.publish(msg)

    def _thrust_age(self) -> float | None:
        """Seconds since the last thrust, None before any."""
        if self._thrust_stamp is None:
            return None
        return (self.get_clock().now() - self._thrust_stamp).nanoseconds * 1e-9

    def _stale_age(self) -> float | None:
        """Seconds since the last thrust when beyond the timeout, else None."""
        age = self._thrust_age()
        if age is None:
            return None
        return age if age > self.get_parameter('monitor.stale_timeout').value else None

    def _reading(self) -> _Reading | str | None:
        """The engine at the latest thrust (a str: why it failed); None without thrust or model."""
        a, thrust = self._assessment, self._thrust
        if a is None or thrust is None:
            return None
        cache = self._reading_cache
        if cache is None or cache[0] is not a or cache[1] != thrust:
            try:
                answer: _Reading | str = _read(a, thrust)
            except Exception as error:  # noqa: B902 - e.g. LinAlgError on an extreme model
                answer = self._engine_failed('the state at the latest thrust', error)
            cache = self._reading_cache = (a, thrust, answer)
        return cache[2]

    def _state(self, age: float | None) -> str:
        """What stability_state says: unknown without a model, a fresh thrust or beyond the
        searched range; the last good state while the engine fails at this thrust."""
        if self._assessment is None or self._thrust is None or age is not None:
            return UNKNOWN
        reading = self._reading()
        if isinstance(reading, str):
            return self._published_state or UNKNOWN
        return UNKNOWN if reading.state is None else reading.state.value

    def _faults(self) -> list[str]:
        """Failures that leave the outputs on an older model: sentences for diagnostics."""
        faults = []
        for source, kept in (('parameters', 'model and settings'), ('payload', 'model')):
            if source in self._rebuild_errors:
                faults.append(f'{_sentence(self._rebuild_errors[source])}; the previous {kept} '
                              f'keep{"s" if kept == "model" else ""} running.')
        if self._callback_error is not None:
            faults.append(f'{_sentence(self._callback_error[1])}.')
        return faults

    def _publish_state(self, force: bool = False) -> None:
        """Publish margin and state on new data (force) and whenever state or level changes."""
        age = self._stale_age()
        state = self._state(age)
        level = self._level_and_message(age)[0]
        reading = self._reading() if age is None else None
        key = (state, level, tuple(self._faults()), reading if isinstance(reading, str) else None)
        changed = key != self._last_published
        if not (force or changed):
            return
        if not isinstance(reading, str):  # else the last good state stays
            if state != UNKNOWN:
                self._publish(self._margin_pub, Float64(data=reading.margin))
            self._publish(self._state_pub, String(data=state))
            self._published_state = state
        if changed:
            self._last_published = key
            self._publish_diagnostics()

    def _level_and_message(self, age: float | None) -> tuple[int, str]:
        if self._assessment is None:
            return DiagnosticStatus.ERROR, f'No valid model: {self._model_error}.'
        level, message = self._reading_level_and_message(age)
        faults = self._faults()
        if faults:
            return DiagnosticStatus.ERROR, ' '.join([*faults, message])
        return level, message

    def _reading_level_and_message(self, age: float | None) -> tuple[int, str]:
        a = self._assessment
        if self._thrust is None:
            return DiagnosticStatus.STALE, 'No thrust received yet.'
        if age is not None:
            timeout = self.get_parameter('monitor.stale_timeout').value
            return DiagnosticStatus.STALE, f'No thrust for {age:.1f} s (timeout {timeout:g} s).'
        thrust = self._thrust
        # Beyond the critical thrust this is the state at that very load (the spectrum there
        # while the windows are not complete), so a restabilised window is told correctly.
        reading = self._reading()
        if isinstance(reading, str):
            return DiagnosticStatus.ERROR, (
                f'{_sentence(reading)} (thrust {_kilonewtons(thrust)}); the last good state '
                f'({self._published_state or UNKNOWN}) is kept.')
        state = reading.state
        first = ('' if math.isinf(a.critical_thrust) else
                 f'; the first critical thrust is {_kilonewtons(a.critical_thrust)} '
                 f'({a.mode.value})')
        if state is None:
            return DiagnosticStatus.WARN, (
                f'Thrust {_kilonewtons(thrust)} is beyond the searched range (p_max '
                f'{a.result.p_max:g} = {_kilonewtons(reading.searched_thrust)}); raise '
                f'model.p_max{first}.')
        if math.isinf(a.critical_thrust):
            return DiagnosticStatus.OK, (
                f'Stable at thrust {_kilonewtons(thrust)}; no instability up to the searched '
                f'load of {_kilonewtons(reading.searched_thrust)}.')
        critical = f'{_kilonewtons(a.critical_thrust)} ({a.mode.value})'
        if state is not State.STABLE:
            return DiagnosticStatus.ERROR, (
                f'{state.value.capitalize()} at thrust {_kilonewtons(thrust)}{first}.')
        if thrust > a.critical_thrust:
            return DiagnosticStatus.WARN, (
                f'Thrust {_kilonewtons(thrust)} is beyond the first critical thrust {critical}, '
                f'in a window that restabilises.')
        margin = reading.margin
        warn_margin = self.get_parameter('monitor.warn_margin').value
        if margin < warn_margin:
            return DiagnosticStatus.WARN, (
                f'Stability margin {margin:.2f} is below {warn_margin:g}: thrust '
                f'{_kilonewtons(thrust)}, critical thrust {critical}.')
        return DiagnosticStatus.OK, (
            f'Stable with margin {margin:.2f}: thrust {_kilonewtons(thrust)}, critical thrust '
            f'{critical}.')

    def _publish_diagnostics(self) -> None:
        age = self._stale_age()
        level, message = self._level_and_message(age)
        a = self._assessment
        vehicle = None if a is None else a.vehicle
        reading = self._reading()
        values = {
            'state': self._state(age),
            'thrust_n': _number(self._thrust),
            'critical_thrust_n': _number(None if a is None else a.critical_thrust),
            'margin': _number(reading.margin if isinstance(reading, _Reading) else None),
            'first_instability': 'none' if a is None or a.mode is None else a.mode.value,
            'flutter_frequency_hz': _number(None if a is None else a.flutter_frequency_hz),
            'payload_mass_kg': _number(None if vehicle is None else vehicle.payload_mass),
            'payload_position_m': _number(None if vehicle is None else vehicle.payload_position),
            'payload_rotary_inertia_kg_m2': _number(
                None if vehicle is None else vehicle.payload_rotary_inertia),
            'last_rebuild_ms': _number(
                None if self._rebuild_seconds is None else 1e3 * self._rebuild_seconds, 3),
            'rebuilds': str(self._rebuilds),
            'thrust_messages': str(self._thrust_messages),
            'windows_complete': 'none' if a is None else str(a.complete).lower(),
            'rejected_messages': str(self._rejected['thrust'] + self._rejected['payload']),
        }
        values.update({f'rejected_{kind}': str(count) for kind, count in self._rejected.items()})
        values['engine_errors'] = str(self._engine_errors)
        values['last_engine_error'] = self._last_engine_error or 'none'
        values.update(self._sensitivity_values())
        status = DiagnosticStatus(
            level=level, name=STATUS_NAME, message=message,
            hardware_id=self.get_parameter('monitor.hardware_id').value,
            values=[KeyValue(key=key, value=value) for key, value in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._publish(self._diagnostics_pub, array)

    def _sensitivity_values(self) -> dict[str, str]:
        if self._assessment is None:
            pending = 'not computed: no valid model'
        else:
            pending = ('not computed yet: once the configuration has held for one '
                       'diagnostics period, or on a ~/critical_load request')
        known = self._current_sensitivity()
        if known is None or isinstance(known, str):
            reason = pending if known is None else known
            return {**{key: reason for key in SENSITIVITY_KEYS}, 'sensitivity_hint': reason}
        answer = {key: _derivative(getattr(known, key)) for key in SENSITIVITY_KEYS}
        answer['sensitivity_hint'] = known.hint()
        return answer

    def _on_critical_load(self, request: Trigger.Request,
                          response: Trigger.Response) -> Trigger.Response:
        try:
            self._answer(response)
        except Exception as error:  # noqa: B902 - answer the failure instead of crashing
            response.success = False
            response.message = self._engine_failed('the ~/critical_load request', error)
        return response

    def _answer(self, response: Trigger.Response) -> None:
        if self._assessment is None:
            response.success = False
            response.message = f'no valid model: {self._model_error}'
            return
        a = self._complete()
        thrust = self._thrust
        report = a.to_dict(0.0 if thrust is None else thrust)
        # The state stability_state publishes, and no thrust (nor margin) before any.
        report['state'] = self._state(self._stale_age())
        report['thrust_n'] = thrust
        report['thrust_age_s'] = self._thrust_age()
        if thrust is None:
            report['margin'] = None
        sensitivity = self._compute_sensitivity()
        report['sensitivity'] = (sensitivity.to_dict() if isinstance(sensitivity, Sensitivity)
                                 else {'error': sensitivity})
        response.success = True
        response.message = strict_json.dumps(report)


def main(args: list[str] | None = None) -> None:
    """Run the monitor until Ctrl-C or shutdown (the ``monitor`` executable)."""
    rclpy.init(args=args)
    node = None
    try:
        node = StabilityMonitor()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
