"""The ROS 2 node: thrust and payload messages in, stability margin, state and diagnostics out.

A thin adapter: messages and parameters go to ``beck_monitor.core.monitor.MonitorCore``, which
holds the situation logic (the output contract, doc/node.md); the node publishes the core's
``Outputs`` and the ``beck_monitor.core.diagnostics`` report, and runs the engine jobs the core
asks for. Nothing here knows any mechanics or decides what a situation means.

Threads. The inputs (thrust, payload, accelerometers) are taken on the node's input thread
(``beck_monitor.ros.inputs``), everything else (timers, services, parameters, results) on the
executor's thread; both hold one lock around every callback, so the core has one owner at a
time (a parameter set holds it from its check to its apply). A rebuild the core calls cheap
(``Job.inline``: the reduced model of an undamped column, measured cheap on the same
settings) runs on the thread that asked for it (a payload message, a parameter request, a
timer), within a budget of half the time (``beck_monitor.core.pacing``) so a payload flood
cannot starve thrust.
Everything slower runs on two ``EngineWorker``s, each a thread with a child process behind it
(``beck_monitor.core.worker``: the engine keeps the GIL in its LAPACK calls): the other
rebuilds (damped, a new element count, many modes, the full model) on one, the deferred work
(window search and its extension beyond the searched range, the worst case over the uncertain
parameters, sensitivities) on the other. A worker hands its result back through a guard
condition, and the core commits it only if its configuration is still current (the newest
superseded reduced answer is kept to be shown meanwhile).

Topics (relative, so they can be remapped):

- subscribed best effort and volatile like ``qos_profile_sensor_data`` (any publisher
  matches): ``thrust`` (std_msgs/Float64, N, negative is tension; the callback takes the
  message info, whose publication sequence numbers count messages lost before the node, and
  takes the thrust queued behind it in the same call, answering the newest),
  ``payload`` (geometry_msgs/Inertia: ``m`` kg, ``com.x`` m from the clamped end, ``iyy``
  kg m^2), ``payload_mass`` and ``payload_position`` (std_msgs/Float64, kg and m);
- published RELIABLE + TRANSIENT_LOCAL, depth 1: ``stability_margin`` (Float64),
  ``stability_state`` (String), ``critical_thrust`` (Float64, N), and their worst cases over
  the ``uncertainty.*`` ranges ``stability_margin_worst`` and ``critical_thrust_worst``
  (Float64; NaN while not known);
- ``/diagnostics`` (diagnostic_msgs/DiagnosticArray), status ``<fully qualified name>:
  stability``, every ``monitor.diagnostics_period`` and whenever the situation changes.

Service ``~/critical_load`` (std_srvs/Trigger): what is known now, as strict JSON; it also
starts the deferred work at once.

Clocks. Staleness, pacing and the diagnostics period run on the steady clock, whatever
``use_sim_time`` says: a monitor must see its thrust stop even while a simulation clock is
paused. The diagnostics header stamp is the node's clock (simulation time with
``use_sim_time``), as for every other message stamp.
"""

from __future__ import annotations

from collections.abc import Callable
import functools
import math
import queue
import signal
import struct
import sys
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Inertia
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterNotDeclaredException,
)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    qos_profile_sensor_data,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger
from threadpoolctl import threadpool_limits

from beck_monitor.core import diagnostics, params, report, strict_json
from beck_monitor.core.memory import return_large_blocks
from beck_monitor.core.monitor import (
    Escalation,
    Failure,
    IdentificationFailure,
    Job,
    Level,
    MonitorCore,
    Outputs,
    rebuild_preparation,
)
from beck_monitor.core.pacing import RebuildPacer
from beck_monitor.core.worker import EngineWorker
from beck_monitor.engine.quantities import significant
from beck_monitor.ros import dds
from beck_monitor.ros.inputs import InputThread, unserved

# The status name at the root namespace; under a namespace it is that node's full name.
STATUS_NAME = f'/{params.NODE_NAME}: stability'
SENSITIVITY_KEYS = diagnostics.SENSITIVITY_KEYS

# Latched state outputs: a late subscriber (a dashboard, a logger) sees the current value at once.
STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

# Thrust arriving while the node is busy (a reduced rebuild, a parameter request, a burst)
# waits here instead of being dropped: 0.2 s of a 5 kHz stream.
THRUST_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=qos_profile_sensor_data.reliability,
    durability=qos_profile_sensor_data.durability,
)

# At most this many queued thrust messages are taken in one callback, so the other callbacks
# still get their turn.
THRUST_BATCH = 100

# Accelerometer samples (sensor data): best effort and volatile, any publisher matches; 0.5 s
# of a 1 kHz sensor waits here while the executor is busy.
IMU_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=500,
    reliability=qos_profile_sensor_data.reliability,
    durability=qos_profile_sensor_data.durability,
)
VIBRATION_BATCH = 100

# An Imu is taken serialized and only its stamp and linear_acceleration.y are read from the
# CDR bytes: converting the whole message to Python (three covariance arrays) costs many
# times the rest of a sample's path (bench/latency.py, doc/benchmarks.md). Plain CDR, after
# the 4-byte encapsulation header (byte 1: 1 little endian, 0 big endian): stamp sec (int32),
# nanosec (uint32), frame_id (uint32 length with the NUL, the bytes), then doubles aligned to
# 8 from the start of the data: orientation (4), its covariance (9), angular_velocity (3),
# its covariance (9), linear_acceleration (x, y, z).
_CDR_ORDER = {b'\x00\x01': '<', b'\x00\x00': '>'}
_IMU_Y_AFTER_FRAME = 8 * (4 + 9 + 3 + 9 + 1)
_IMU_AFTER_FRAME = 8 * (4 + 9 + 3 + 9 + 3 + 9)


def imu_sample(raw: bytes) -> tuple[float, float]:
    """Stamp (s) and lateral acceleration ``linear_acceleration.y`` (m/s^2) of a serialized
    ``sensor_msgs/Imu``; any other encoding than plain CDR is deserialized in full."""
    order = _CDR_ORDER.get(raw[:2])
    if order is not None:
        try:
            sec, nanosec, length = struct.unpack_from(order + 'iII', raw, 4)
            doubles = (12 + length + 7) & ~7
            if len(raw) >= 4 + doubles + _IMU_AFTER_FRAME:
                (y,) = struct.unpack_from(order + 'd', raw, 4 + doubles + _IMU_Y_AFTER_FRAME)
                return sec + 1e-9 * nanosec, y
        except struct.error:
            pass
    # Not plain CDR, or shorter than an Imu: the full deserialization reads it or says why.
    msg = deserialize_message(raw, Imu)
    stamp = msg.header.stamp
    return stamp.sec + 1e-9 * stamp.nanosec, msg.linear_acceleration.y


# Payload values are absolute, so only the newest matters: a rebuild never answers a payload
# that a later message has already replaced (best effort and volatile like sensor data, so any
# publisher matches).
PAYLOAD_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=qos_profile_sensor_data.reliability,
    durability=qos_profile_sensor_data.durability,
)

# rclpy's default QoS-event handlers warn of a peer with incompatible QoS or type. These
# readers (best effort, volatile) accept every writer and these writers (reliable, transient
# local) satisfy every reader, and a mistyped peer is reported by the peer too; but each
# handler is a waitable the executor adds to every wait, a large share of the node's CPU at
# a high thrust rate (bench/latency.py).
_NO_PUBLISHER_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)
_NO_SUBSCRIPTION_EVENTS = SubscriptionEventCallbacks(use_default_callbacks=False)

# Situations whose state needs the deferred window search at once.
_NEEDS_SEARCH = frozenset({'beyond range', 'unstable', 'restabilised'})
_LOG_PERIOD = 1.0  # s between two log lines of one kind of rejection or failure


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
        description=f'{spec.description} ({unit})' if unit else spec.description,
        read_only=spec.read_only,
    )
    if spec.items is not None:
        # An empty list has no ROS type (rclpy would call it a byte array) and an unset
        # parameter breaks `ros2 param get` and `dump`: an array is declared empty and
        # dynamically typed, and its elements are checked against the spec.
        descriptor.dynamic_typing = True
        descriptor.additional_constraints = (
            'a list of non-empty strings'
            if spec.items is str
            else f'a list of numbers, each {spec.low:g} to {spec.high:g} {spec.unit}'.rstrip()
        )
        return descriptor
    if spec.low is None and spec.high is None:
        return descriptor
    low = -math.inf if spec.low is None else spec.low
    high = math.inf if spec.high is None else spec.high
    if spec.kind is float:
        descriptor.floating_point_range = [
            FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)
        ]
    elif spec.kind is int:
        descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
    descriptor.additional_constraints = f'{low:g} to {high:g} {spec.unit}'.rstrip()
    return descriptor


def _declared_type(spec: params.ParameterSpec) -> Parameter.Type:
    """The ROS type a parameter is declared with (an empty array's type is its items')."""
    if spec.items is str:
        return Parameter.Type.STRING_ARRAY
    if spec.items is float:
        return Parameter.Type.DOUBLE_ARRAY
    return Parameter.Type.from_parameter_value(spec.default)


def _as_declared(spec: params.ParameterSpec, parameter: Parameter) -> Parameter:
    """An integer for a double parameter as the double meant (`-p vehicle.length:=7`, and
    `[1, 4]` for a double array)."""
    if parameter.type_ is Parameter.Type.NOT_SET:
        return parameter
    value = spec.as_declared(parameter.value)
    if value is parameter.value:
        return parameter
    return Parameter(parameter.name, _declared_type(spec), list(value) if spec.items else value)


def _check_type(spec: params.ParameterSpec, parameter: Parameter) -> None:
    """Raise ValueError naming the problem unless ``parameter`` fits ``spec`` (and ROS)."""
    spec.check(parameter.value)
    if spec.items is not None and not parameter.value:
        return  # an empty array, whatever type ROS gives it
    # spec.check accepts 2.0 for an integer; the declared type does not.
    declared = _declared_type(spec)
    if parameter.type_ is not declared:
        raise ValueError(
            f'{spec.name} must be of type {declared.name.lower()}, got {parameter.value!r}'
        )


def _refusal(spec: params.ParameterSpec, override: Parameter | None, error: Exception) -> str:
    """Why ROS refused the startup value ``override`` of ``spec``, in the table's words as a
    change at runtime has them (rclpy's own say neither the unit nor which bound)."""
    if override is not None:
        try:
            _check_type(spec, override)
        except ValueError as refused:
            return str(refused)
    return f'{spec.name}: {error}'


def _command_line_parameters(arguments: list[str]) -> dict[str, str]:
    """``name -> value text`` of the ``-p``/``--param`` options in the ROS arguments of a
    command line (the last of each name, as ROS takes them)."""
    found: dict[str, str] = {}
    inside = False
    words = iter(arguments)
    for word in words:
        if word == '--ros-args':
            inside = True
        elif word == '--':
            inside = False
        elif inside and word in ('-p', '--param'):
            name, _, text = next(words, '').partition(':=')
            if text:
                found[name] = text
    return found


def _same(a: float, b: float | None) -> bool:
    """Equal, with NaN equal to NaN (an unknown value republished is no news)."""
    return b is not None and (a == b or (math.isnan(a) and math.isnan(b)))


class StabilityMonitor(Node):
    """Publishes the stability margin and state of the hull at the measured thrust.

    Parameters
    ----------
    worker_processes : bool
        Run the slow engine jobs in child processes (default; see ``beck_monitor.core.worker``);
        False keeps them on worker threads of this process, for tests that patch the engine.
    **kwargs
        Forwarded to ``rclpy.node.Node`` (``context``, ``parameter_overrides``, ``namespace``).
    """

    def __init__(
        self, worker_processes: bool = True, arguments: list[str] | None = None, **kwargs: Any
    ) -> None:
        super().__init__(params.NODE_NAME, **kwargs)
        startup_errors = self._declare_parameters()
        ignored = self._ignored_overrides(arguments or [], startup_errors)
        self._name = self.get_fully_qualified_name()
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._failed_check: set[str] = set()  # counted in the pre-set hook of this call
        self._logged: dict[str, float] = {}  # steady time each kind of line was last logged
        self._published: dict[str, Any] = {}  # the last value sent on each output
        self._diagnosed: tuple | None = None  # (level, situation, state) last diagnosed
        self._pacer = RebuildPacer()  # inline rebuilds: at most half this thread's time
        self._closed = False
        # Held by every callback: the executor's thread and the input thread take turns at
        # the core (re-entrant: a parameter set from a callback runs the parameter hooks).
        self._lock = threading.RLock()
        self._ready = False  # a 'ready: ...' line was logged for the running model
        self.core = MonitorCore(
            self._parameter_values(), self._name, tuple(startup_errors), self._now()
        )

        def publisher(kind: Any, topic: str) -> Any:
            return self.create_publisher(
                kind, topic, STATE_QOS, event_callbacks=_NO_PUBLISHER_EVENTS
            )

        self._margin_pub = publisher(Float64, 'stability_margin')
        self._state_pub = publisher(String, 'stability_state')
        self._critical_pub = publisher(Float64, 'critical_thrust')
        self._margin_worst_pub = publisher(Float64, 'stability_margin_worst')
        self._critical_worst_pub = publisher(Float64, 'critical_thrust_worst')
        self._margin_identified_pub = publisher(Float64, 'stability_margin_identified')
        self._critical_identified_pub = publisher(Float64, 'critical_thrust_identified')
        # diagnostic_updater's convention: absolute topic, reliable, volatile, depth 1. Its
        # readers may ask for more than volatile, so it keeps rclpy's warnings.
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 1)

        # The inputs are taken on a thread of their own (beck_monitor.ros.inputs), under the
        # lock every other callback holds.
        inputs_group = unserved()

        def subscribe(
            kind: Any, topic: str, callback: Any, qos: QoSProfile, raw: bool = False
        ) -> Any:
            return self.create_subscription(
                kind,
                topic,
                self._guarded(f'{topic} message', callback),
                qos,
                callback_group=inputs_group,
                event_callbacks=_NO_SUBSCRIPTION_EVENTS,
                raw=raw,
            )

        self._thrust_sub = subscribe(Float64, 'thrust', self._on_thrust, THRUST_QOS)
        self._payload_subs = [
            subscribe(Inertia, 'payload', self._on_payload, PAYLOAD_QOS),
            subscribe(Float64, 'payload_mass', self._on_payload_mass, PAYLOAD_QOS),
            subscribe(Float64, 'payload_position', self._on_payload_position, PAYLOAD_QOS),
        ]
        self._vibration_subs = []
        # Only a valid configuration's topics (a refused name would raise here).
        topics = self.core.parameters['vibration.topics'] if self.core.window else ()
        for index, topic in enumerate(topics):
            sub = subscribe(
                Imu, topic, functools.partial(self._on_vibration, index), IMU_QOS, raw=True
            )
            self._vibration_subs.append(sub)
        self.fatal: str | None = None  # why the node cannot go on (main stops it)
        self._rebuild_held = False  # an inline rebuild waits for the budget
        self._inputs = InputThread(
            self.context,
            [self._thrust_sub, *self._payload_subs, *self._vibration_subs],
            [True] + [False] * (len(self._payload_subs) + len(self._vibration_subs)),
            due=self._held_rebuild_due,
            on_due=self._guarded('payload rebuild', self._on_held_rebuild),
        )
        self.create_service(Trigger, '~/critical_load', self._locked(self._on_critical_load))

        self._results: queue.SimpleQueue[tuple[Job, Any]] = queue.SimpleQueue()
        self._results_ready = self.create_guard_condition(
            self._guarded('engine result', self._on_results)
        )
        # Its engine process started and prepared at once: the first rebuild sent to it (a
        # preempted stream's, a parameter request's) does not wait for its start.
        self._rebuild_worker = EngineWorker(
            'beck_monitor rebuild',
            self._hand_back,
            worker_processes,
            prepare=rebuild_preparation(self.core.settings),
        )
        self._deferred_worker = EngineWorker(
            'beck_monitor deferred', self._hand_back, worker_processes
        )

        self._timers: list[Any] = []
        self._restart_timers()
        self.create_timer(
            1.0,
            self._guarded('publisher count', self._count_thrust_publishers),
            clock=self._steady,
        )

        # Registered after declaration so the callbacks see only runtime changes.
        # Under the lock already: set_parameters holds it around the whole set.
        self.add_pre_set_parameters_callback(self._pre_set_parameters)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(
            self._guarded('parameter change', self._post_set_parameters)
        )

        self._log(Level.OK, dds.describe())
        for refusal in ignored:
            self.core.rejected['parameters'] += 1
            self._log(Level.WARN, f'parameter override rejected: {refusal}')
        for name in self._unknown_overrides():
            self.core.rejected['parameters'] += 1
            self._log(Level.WARN, f'{name} is not a parameter of beck_monitor: ignored (a typo?)')
        if self.core.vibration_problem is not None:
            # Read-only: nothing repairs it while the node runs, so the log says it at once.
            self._log(Level.WARN, self.core.identification_status(self._now()).message)
        self._dispatch()
        self._refresh(new_thrust=False)  # logs 'ready: ...' for a model built already
        if not self._ready:
            self._announce()
        self._inputs.start()

    def _guarded(self, what: str, callback: Callable[..., None]) -> Callable[..., None]:
        """``callback`` for ROS: whatever it raises is counted, logged and diagnosed."""

        @functools.wraps(callback)  # keeps the signature rclpy reads (message info or not)
        def run(*args: Any) -> None:
            with self._lock:
                try:
                    callback(*args)
                except Exception as error:  # noqa: B902 - no exception may leave a callback
                    failure = self.core.failed(Failure.of(what, error))
                    self._log(Level.ERROR, failure.reason, what)
                    try:
                        self._publish_diagnostics()
                    except Exception:  # noqa: B902 - logged above already
                        pass

        return run

    def set_parameters(self, parameter_list: list[Parameter]) -> list[SetParametersResult]:
        # The whole set under the lock, not each hook alone: between the on-set check and the
        # post-set apply no payload message may change what was checked.
        with self._lock:
            return super().set_parameters(parameter_list)

    def set_parameters_atomically(self, parameter_list: list[Parameter]) -> SetParametersResult:
        with self._lock:  # the parameter services' path (ros2 param set)
            return super().set_parameters_atomically(parameter_list)

    def _locked(self, callback: Callable[..., Any]) -> Callable[..., Any]:
        """``callback`` run under the lock of the core (the executor's and the input
        thread's callbacks take turns)."""

        @functools.wraps(callback)
        def run(*args: Any) -> Any:
            with self._lock:
                return callback(*args)

        return run

    def _now(self) -> float:
        # The steady clock of the timers (rcutils' steady time is CLOCK_MONOTONIC, as is
        # time.monotonic), read without making an rclpy Time: asked several times per message.
        return time.monotonic()

    def _log(self, level: Level, text: str, kind: str | None = None) -> None:
        """Log ``text`` under the node's full name; a ``kind`` is throttled to _LOG_PERIOD."""
        if kind is not None:
            now = time.monotonic()
            if now < self._logged.get(kind, -math.inf) + _LOG_PERIOD:
                return
            self._logged[kind] = now
        text = text if text.startswith(self._name + ': ') else f'{self._name}: {text}'
        # rclpy keys a logger call to its line, which must keep one severity.
        if level is Level.OK:
            self.get_logger().info(text)
        elif level is Level.WARN:
            self.get_logger().warning(text)
        else:
            self.get_logger().error(text)

    def _announce(self) -> None:
        core = self.core
        if core.vehicle is None:
            self._log(
                Level.ERROR,
                f'invalid parameters, running without a model until they '
                f'are corrected: {core.problem}',
            )
        elif core.model_running:
            self._ready = True
            a, v = core.assessment, core.vehicle
            mode = 'none' if a.mode is None else a.mode.value
            self._log(
                Level.OK,
                f'ready: critical thrust {significant(a.critical_thrust)} N ({mode}), '
                f'payload {significant(v.payload_mass)} kg at {significant(v.payload_position)} '
                f'm, model built in {significant(1e3 * a.build_seconds, 3)} ms',
            )
        else:
            self._log(Level.OK, 'ready: the model is being built')

    # Parameters -----------------------------------------------------------------------------

    def _declare_parameters(self) -> list[str]:
        errors = []
        for spec in params.PARAMETERS:
            # `-p vehicle.length:=7` or `length: 7` in YAML: the double meant, as at runtime.
            override = self._parameter_overrides.get(spec.name)
            if override is not None:
                self._parameter_overrides[spec.name] = _as_declared(spec, override)
            default = list(spec.default) if spec.items is not None else spec.default
            if override is not None and override.type_ is Parameter.Type.NOT_SET:
                # rcl reads `topics: []` as no value: the (empty) default holds.
                del self._parameter_overrides[spec.name]
            try:
                # An array's elements are the core's to check (MonitorCore.vibration_problem).
                self.declare_parameter(spec.name, default, parameter_descriptor(spec))
            except (InvalidParameterTypeException, InvalidParameterValueException) as error:
                # Keep running on the default so the parameter can still be set at runtime;
                # the model stays off until the whole set is valid.
                if not self.has_parameter(spec.name):
                    self.declare_parameter(
                        spec.name, default, parameter_descriptor(spec), ignore_override=True
                    )
                errors.append(_refusal(spec, self._parameter_overrides.get(spec.name), error))
        return errors

    def _unknown_overrides(self) -> list[str]:
        """The names given in a parameter file or ``-p`` that the node does not declare, but
        for rclpy's own (``use_sim_time``, the QoS overrides, the type description service):
        rclpy keeps them aside unused, so a misspelt name would leave its default silently."""
        own = ('use_sim_time', 'start_type_description_service')
        return sorted(
            name
            for name in self._parameter_overrides
            if not self.has_parameter(name)
            and name not in own
            and not name.startswith('qos_overrides.')
        )

    def _ignored_overrides(self, arguments: list[str], startup_errors: list[str]) -> list[str]:
        """The ``-p name:=value`` of the command line ``arguments`` that did not take: with
        ``--params-file``, ROS drops an override whose type differs from the file's value
        without a word. Each as a refusal in words, naming the value that holds instead."""
        import yaml

        refusals = []
        for name, text in _command_line_parameters(arguments).items():
            spec = params.SPECS.get(name)
            if spec is None or any(name in error for error in startup_errors):
                continue
            held = self._value(spec)
            try:
                value = yaml.safe_load(text)
                if value == held:
                    continue
                _check_type(spec, _as_declared(spec, Parameter(name, value=value)))
            except Exception as error:  # noqa: B902 - yaml, Parameter or the check
                refusals.append(f'{name}:={text}: {error}; {name} is {held!r}')
        return refusals

    def _parameter_values(self) -> dict[str, Any]:
        return {spec.name: self._value(spec) for spec in params.PARAMETERS}

    def _value(self, spec: params.ParameterSpec) -> Any:
        value = self.get_parameter(spec.name).value
        return tuple(value) if spec.items is not None else value

    def _pre_set_parameters(self, parameters: list[Parameter]) -> list[Parameter]:
        # `ros2 param set ... vehicle.length 7` arrives as an integer; take it as the double
        # the user meant rather than failing on the type. Then check each value, so that what
        # ROS rejects itself (type, range) is counted and logged like every other rejection.
        self._failed_check = set()
        unknown = sorted({p.name for p in parameters if not self.has_parameter(p.name)})
        if unknown:
            # rclpy refuses them after this hook, but its reason lists no name (it reads the
            # names from a generator it has just used up) and nothing is counted or logged.
            self.core.rejected['parameters'] += 1
            self._log(
                Level.WARN,
                f'parameter change rejected: {", ".join(unknown)} is not a parameter of '
                f'beck_monitor (a typo?); {self.core.what_keeps_running()}',
                'parameters',
            )
            self._publish_diagnostics()
            raise ParameterNotDeclaredException(unknown)
        result = []
        for parameter in parameters:
            spec = params.SPECS.get(parameter.name)
            if spec is not None:
                try:
                    parameter = _as_declared(spec, parameter)
                    _check_type(spec, parameter)
                except Exception as error:  # noqa: B902 - ROS or on-set rejects it
                    self._failed_check.add(parameter.name)
                    self.core.rejected['parameters'] += 1
                    self._log(
                        Level.WARN,
                        f'parameter change rejected: {error}; {self.core.what_keeps_running()}',
                        'parameters',
                    )
            result.append(parameter)
        return result

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        # Only validates: applying happens in _post_set_parameters once ROS has stored them.
        owned = {p.name: p.value for p in parameters if p.name in params.SPECS}
        try:
            refusal = self.core.check_parameters(owned)
        except Exception as error:  # noqa: B902 - refuse rather than take the node down
            refusal = self.core.failed(Failure.of('the parameter check', error))
        if refusal is None:
            return SetParametersResult(successful=True)
        if not self._failed_check & set(owned):  # else counted in the pre-set hook
            self.core.rejected['parameters'] += 1
        reason = f'rejected: {refusal.reason}'
        self._log(Level.WARN, f'parameter change {owned} {reason}', 'parameters')
        self._publish_diagnostics()
        return SetParametersResult(successful=False, reason=reason)

    def _post_set_parameters(self, parameters: list[Parameter]) -> None:
        owned = {p.name: p.value for p in parameters if p.name in params.SPECS}
        if not owned:
            return
        self.core.apply_parameters(owned, self._now())
        if owned.keys() & {'monitor.diagnostics_period', 'monitor.stale_timeout'}:
            self._restart_timers()
        self._dispatch()
        self._refresh(new_thrust=False)

    def _restart_timers(self) -> None:
        for timer in self._timers:
            self.destroy_timer(timer)
        period = self.get_parameter('monitor.diagnostics_period').value
        timeout = self.get_parameter('monitor.stale_timeout').value
        # Checked a few times per timeout so 'unknown' follows within a fraction of it.
        check = 0.1 if timeout == 0.0 else min(0.1, max(0.01, timeout / 4.0))
        self._timers = [
            self.create_timer(
                period,
                self._guarded('diagnostics', self._on_diagnostics_timer),
                clock=self._steady,
            ),
            self.create_timer(
                check, self._guarded('stale check', self._on_check_timer), clock=self._steady
            ),
        ]

    # Engine jobs ----------------------------------------------------------------------------

    def _dispatch(self) -> None:
        """Start what the core asks for: a rebuild (here if cheap, paced), deferred jobs."""
        core, now = self.core, self._now()
        # Work for an older configuration holds neither worker (its result would be discarded).
        self._rebuild_worker.abandon(core.generation)
        self._deferred_worker.abandon(core.generation)
        if not core.model_running:
            wait = self._pacer.wait(now)
            if wait > 0.0:
                # The input thread runs it once the budget allows (a timer reset from this
                # thread would not wake an executor already waiting: it was seen to fire up to
                # its 0.1 s spin period late).
                self._rebuild_held = True
                self._inputs.wake()
            else:
                job = core.rebuild_job(now)
                if job is not None and job.inline:
                    start, cpu = self._now(), time.thread_time()
                    result = job.run()
                    core.commit(job, result, self._now())
                    self._committed(job, result)
                    # Whatever the rebuild answered (an Escalation costs its time too); its
                    # processor time, which preemption does not stretch (core.pacing).
                    self._pacer.spent(start, self._now(), time.thread_time() - cpu)
                    # An Escalation asks for the full model at once, on the worker.
                    job = core.rebuild_job(now) if isinstance(result, Escalation) else None
                if job is not None and not job.inline:
                    self._rebuild_worker.submit(job)
        hold = self.get_parameter('monitor.diagnostics_period').value
        while (job := core.deferred_job(now, hold)) is not None:
            self._deferred_worker.submit(job)

    def _hand_back(self, job: Job, result: Any) -> None:
        # On a worker thread: hand over to the executor's thread, which owns the core.
        if self._closed:
            return
        self._results.put((job, result))
        try:
            self._results_ready.trigger()
        except Exception:  # noqa: B902 - the node is going down; nothing waits for it
            pass

    def _on_results(self) -> None:
        while True:
            try:
                job, result = self._results.get_nowait()
            except queue.Empty:
                break
            if self.core.commit(job, result, self._now()):
                self._committed(job, result)
        self._dispatch()
        self._refresh(new_thrust=False)

    def _committed(self, job: Job, result: Any) -> None:
        if isinstance(result, IdentificationFailure):
            self._log(Level.WARN, result.reason, 'identification')
            self._publish_diagnostics()
        elif isinstance(result, Failure):
            self._log(Level.ERROR, result.reason, result.reason.split(':')[0])
            # At once, whether or not the situation changes (engine_errors, the reason).
            self._publish_diagnostics()

    def _held_rebuild_due(self) -> float | None:
        # Asked by the input thread before and after each wait (a flag and a float: no lock).
        return self._pacer.wait(self._now()) if self._rebuild_held else None

    def _on_held_rebuild(self) -> None:
        self._rebuild_held = False
        self._dispatch()
        self._refresh(new_thrust=False)

    def _on_check_timer(self) -> None:
        failed = self._inputs.failed
        if failed is not None and self.fatal is None:
            # Nothing is taken any more, and with monitor.stale_timeout 0 the outputs would
            # never turn unknown: the node says why and stops (main exits with status 1, so a
            # respawning launch starts it again).
            failure = self.core.failed(Failure.of('the input thread', failed))
            self.fatal = f'{failure.reason}; no thrust, payload or vibration is taken'
            self._log(Level.ERROR, f'{self.fatal}: stopping')
            self._publish_diagnostics()
        self._dispatch()
        self._refresh(new_thrust=False)

    def _on_diagnostics_timer(self) -> None:
        self._dispatch()
        self._refresh(new_thrust=False)
        self._publish_diagnostics()

    def _count_thrust_publishers(self) -> None:
        self.core.thrust_loss.set_publishers(self.count_publishers(self._thrust_sub.topic_name))

    # Inputs ---------------------------------------------------------------------------------

    def _on_thrust(self, msg: Float64, info: dict[str, Any]) -> None:
        taken = self._take_thrust(msg, info)
        # Thrust that queued up meanwhile is taken here too, as rclpy's executor takes it
        # (one wait of the executor costs many times the callback): each message is counted
        # and checked, and one margin answers the newest.
        for _ in range(THRUST_BATCH - 1):
            with self._thrust_sub.handle:
                pending = self._thrust_sub.handle.take_message(Float64, False)
            if pending is None:
                break
            taken = self._take_thrust(*pending) or taken
        if taken:
            self._refresh(new_thrust=True)

    def _take_thrust(self, msg: Float64, info: dict[str, Any]) -> bool:
        rejected = self.core.on_thrust(
            msg.data, self._now(), info.get('publication_sequence_number')
        )
        if rejected is not None:
            self._log(Level.WARN, f'rejected thrust message: {rejected}', 'thrust')
            return False
        return True

    def _on_vibration(self, index: int, raw: bytes) -> None:
        # Samples queued behind this one are taken in the same call, as for thrust: at a few
        # kHz of samples, one wait of the executor per message would cost more than the rest.
        sub = self._vibration_subs[index]
        self._take_vibration(index, raw)
        for _ in range(VIBRATION_BATCH - 1):
            with sub.handle:
                pending = sub.handle.take_message(Imu, True)
            if pending is None:
                break
            self._take_vibration(index, pending[0])

    def _take_vibration(self, index: int, raw: bytes) -> None:
        try:
            stamp, value = imu_sample(raw)
        except Exception as error:  # noqa: B902 - a malformed message is bad input
            self.core.rejected['vibration'] += 1
            rejected: str | None = f'not a sensor_msgs/Imu: {type(error).__name__}: {error}'
        else:
            rejected = self.core.on_vibration(index, stamp, value, self._now())
        if rejected is not None:
            topic = self.core.parameters['vibration.topics'][index]
            self._log(Level.WARN, f'rejected {topic} message: {rejected}', 'vibration')

    def _on_payload(self, msg: Inertia) -> None:
        self._payload(mass=msg.m, position=msg.com.x, rotary_inertia=msg.iyy)

    def _on_payload_mass(self, msg: Float64) -> None:
        self._payload(mass=msg.data)

    def _on_payload_position(self, msg: Float64) -> None:
        self._payload(position=msg.data)

    def _payload(self, **fields: float) -> None:
        rejected = self.core.on_payload(self._now(), **fields)
        if rejected is not None:
            self._log(Level.WARN, f'rejected payload message: {rejected}', 'payload')
            return
        self._dispatch()
        self._refresh(new_thrust=False)

    # Outputs --------------------------------------------------------------------------------

    def _send(self, topic: str, publisher: Any, msg: Any, value: Any) -> None:
        self._published[topic] = value
        publisher.publish(msg)

    def _refresh(self, new_thrust: bool) -> None:
        """Publish what changed; the margin also on every new thrust."""
        if self.core.vehicle is None:
            self._ready = False  # the next model is a repair, and logged as one
        elif not self._ready and self.core.model_running:
            self._announce()
        out = self.core.outputs(self._now())
        if new_thrust or not _same(out.margin, self._published.get('margin')):
            self._send('margin', self._margin_pub, Float64(data=out.margin), out.margin)
        if out.state != self._published.get('state'):
            self._send('state', self._state_pub, String(data=out.state), out.state)
            change = self.core.state_change(out)
            if change is not None:
                self._log(*change)
        if not _same(out.critical_thrust, self._published.get('critical')):
            self._send(
                'critical',
                self._critical_pub,
                Float64(data=out.critical_thrust),
                out.critical_thrust,
            )
        if new_thrust or not _same(out.margin_worst, self._published.get('margin_worst')):
            self._send(
                'margin_worst',
                self._margin_worst_pub,
                Float64(data=out.margin_worst),
                out.margin_worst,
            )
        if not _same(out.critical_thrust_worst, self._published.get('critical_worst')):
            self._send(
                'critical_worst',
                self._critical_worst_pub,
                Float64(data=out.critical_thrust_worst),
                out.critical_thrust_worst,
            )
        if new_thrust or not _same(
            out.margin_identified, self._published.get('margin_identified')
        ):
            self._send(
                'margin_identified',
                self._margin_identified_pub,
                Float64(data=out.margin_identified),
                out.margin_identified,
            )
        if not _same(out.critical_thrust_identified, self._published.get('critical_identified')):
            self._send(
                'critical_identified',
                self._critical_identified_pub,
                Float64(data=out.critical_thrust_identified),
                out.critical_thrust_identified,
            )
        key = (out.level, out.situation, out.state, out.identification)
        if key != self._diagnosed:
            self._publish_diagnostics(out)
        if new_thrust and out.situation in _NEEDS_SEARCH:
            self._dispatch()

    def _publish_diagnostics(self, out: Outputs | None = None) -> None:
        now = self._now()
        out = self.core.outputs(now) if out is None else out
        self._diagnosed = (out.level, out.situation, out.state, out.identification)
        report = diagnostics.compose(
            self.core, out, now, self.get_parameter('monitor.hardware_id').value
        )
        status = DiagnosticStatus(
            level=int(report.level).to_bytes(1, 'little'),
            name=report.name,
            message=report.message,
            hardware_id=report.hardware_id,
            values=[KeyValue(key=key, value=value) for key, value in report.values],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(array)

    def _on_critical_load(
        self, request: Trigger.Request, response: Trigger.Response
    ) -> Trigger.Response:
        self.core.request()
        self._dispatch()
        now = self._now()
        out = self.core.outputs(now)
        try:
            report = self._report(out, now)
        except Exception as error:  # noqa: B902 - answer the failure instead of crashing
            response.success = False
            response.message = Failure.of('the ~/critical_load request', error).reason
            self._log(Level.ERROR, response.message, 'critical_load')
            return response
        response.success = report is not None
        response.message = out.message if report is None else strict_json.dumps(report)
        return response

    def _report(self, out: Outputs, now: float) -> dict[str, Any] | None:
        """The service's answer (``report.service_report``)."""
        return report.service_report(self.core, out, now, self._name)

    def close(self) -> None:
        """Stop the input and worker threads (the node's destroy_node does the rest)."""
        self._inputs.stop()
        with self._lock:  # a callback of the executor in progress ends first
            self._closed = True
            self._rebuild_worker.stop()
            self._deferred_worker.stop()

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def _one_blas_thread() -> None:
    """Hold BLAS to the calling thread for the process's life.

    The node's eigenproblems are small (the reduced model's, on the input thread): a second
    BLAS thread only adds its wake-up to a call, on a core the middleware's threads and the
    node's peers need. The engine processes hold to one thread too (``core.worker``).
    """
    threadpool_limits(limits=1, user_api='blas')


def main(args: list[str] | None = None) -> int:
    """Run the monitor until SIGINT or SIGTERM (the ``monitor`` executable); return the exit
    status: 0, or 1 when the node could not go on (``StabilityMonitor.fatal``, logged).

    rclpy's own signal handler shuts the context down from the handler, which races an
    executor in the middle of taking a message; here the handler only asks the spin loop to
    stop, and the executor, the node and then the context go down in order. A signal while
    the node is being made stops it before it spins. (The executable,
    ``beck_monitor.ros.main``, takes the signals before this module is even imported.)
    """
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    return_large_blocks()
    _one_blas_thread()
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except _rclpy.RCLError as error:
        # rcl's own words: a parameter file it cannot open or parse, a malformed --ros-args.
        print(f'monitor: cannot start: {error}', file=sys.stderr)
        return 1
    node = executor = None
    status = 0
    try:
        if stop.is_set():
            return status
        node = StabilityMonitor(arguments=list(sys.argv if args is None else args))
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok() and node.fatal is None:
            executor.spin_once(timeout_sec=0.1)
        status = 0 if node.fatal is None else 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    # Signals during the imports above are not taken here: ``python -m beck_monitor.ros`` and
    # the ``monitor`` executable take them from their first line (beck_monitor.ros.main).
    sys.exit(main())
