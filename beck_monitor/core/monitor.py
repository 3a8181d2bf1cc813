"""The monitor's situation logic, without ROS: inputs in, what to publish out.

``MonitorCore`` holds what the monitor knows (parameters, the payload received on topics, the
latest thrust, the committed Assessment and the results of the deferred work) and answers, for
any moment, one ``Outputs`` snapshot: margin, state, critical thrust and the diagnostics summary
(the output contract of the README). The ROS node only converts messages, runs the engine jobs
the core asks for and publishes; the tests drive this module with tables of situations.

Configurations and generations. Every change of the wanted configuration (a parameter set that
validates as a whole, a payload from a topic) bumps ``generation``. Engine work is described by
a ``Job`` carrying the generation it was made for; ``commit`` takes its result only while that
generation is still current, so a slow result never overwrites a newer configuration.

Where the work runs. ``Job.inline`` says a rebuild may run on the thread that answers thrust:
the reduced model of an undamped column whose newest rebuild on the same settings was cheap
(``MonitorCore._cheap``; the first model too, which comes back as an ``Escalation`` where a
damped answer fails its check against more modes, and the full model is built elsewhere);
every other rebuild and every deferred job (the window search, its extension beyond the
searched range, the worst case over the uncertain parameters, the sensitivities) are for a
worker. Deferred jobs are
registered in ``DEFERRED``: one more deferred computation is one more entry and, for its
outputs, one more diagnostics task.

The worst case. The ``uncertainty.*`` parameters give intervals of parameters that are never
known well (``params.physical_ranges_from``); they belong to the configuration like every
other parameter, so a change of them is a new generation too. The smallest first critical
thrust over them (``robust.vehicle_worst_case``) is one deferred job: until it is committed
for the current generation, the worst-case outputs are NaN.

Time is the caller's steady clock in seconds (``time.monotonic``), never ROS time: a monitor
must see its inputs stop even when a simulation clock stops or jumps.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from dataclasses import fields as dataclass_fields
import enum
import functools
import math
from typing import Any

from beck_monitor.core import params
from beck_monitor.core.vibration import Pieces, VibrationWindow, window_pieces, WindowData
from beck_monitor.engine.assessment import (
    assess,
    Assessment,
    stability_margin,
    UntrustedReduction,
)
from beck_monitor.engine.column import check_column
from beck_monitor.engine.model import (
    checked_modes,
    prepare_reduction,
    reduction_ready,
    trusted_modes,
    untrusted_reason,
)
from beck_monitor.engine.quantities import MAX_THRUST_N, significant
from beck_monitor.engine.ranges import PhysicalRanges
from beck_monitor.engine.robust import vehicle_worst_case, VehicleWorstCase, with_reasons
from beck_monitor.engine.sensitivity import sensitivities, Sensitivity
from beck_monitor.engine.settings import ModelSettings
from beck_monitor.engine.stability import State
from beck_monitor.engine.vehicle import FieldError, Vehicle
from beck_monitor.measure.identification import (
    identified_ranges,
    identify_segments,
    RecordIdentification,
)
from beck_monitor.measure.records import RecordError

UNKNOWN = 'unknown'

# The window search extends to a thrust beyond the searched range up to this dimensionless
# load (the top of model.p_max's range), with a quarter of headroom above the thrust.
SEARCH_CAP = params.SPECS['model.p_max'].high
EXTENSION_HEADROOM = 1.25

# Payload fields of a topic message and the parameter whose range each obeys.
PAYLOAD_FIELDS = {
    'mass': 'payload.mass',
    'position': 'payload.position',
    'rotary_inertia': 'payload.rotary_inertia',
}

# s: an undamped reduced rebuild runs on the thread answering thrust only while the newest
# one on the same settings cost at most this much processor time (half the 20 ms a thrust
# may wait), and the newest WALL_SAMPLES on them held the thread for at most THRUST_WAIT
# (wall time, the 20 ms themselves) at the median.
INLINE_BUDGET = 0.01
THRUST_WAIT = 0.02
WALL_SAMPLES = 5

# Samples taken less than this long ago (s, steady) mean the accelerometers are sending: a
# window started again (a payload change) is collecting, not without data.
NO_DATA_AFTER = 1.0

# Parameters whose change makes a new configuration; monitor.* only changes how results are
# shown. An uncertainty.* change alone keeps the Assessment and needs only a new worst case.
MODEL_PREFIXES = ('vehicle.', 'payload.', 'support.', 'model.', 'uncertainty.')


def _reduced_modes(settings: ModelSettings) -> tuple[int | None, int | None]:
    """The modes of a reduced model a rebuild answers with: the trusted ones, or the richer
    model a damped answer was checked on."""
    modes = trusted_modes(settings)
    return modes, None if modes is None else checked_modes(modes, settings.elements)


class Level(enum.IntEnum):
    """Diagnostics levels, numbered as diagnostic_msgs/DiagnosticStatus."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


@dataclass(frozen=True)
class Escalation:
    """An inline rebuild's answer that the reduced model is not to be trusted for this
    configuration (``reason``): the full model answers, on the worker."""

    reason: str


@dataclass(frozen=True)
class Failure:
    """Why a computation has no result: a value, never an exception leaving a callback."""

    reason: str

    @classmethod
    def of(cls, what: str, error: Exception) -> Failure:
        return cls(f'{what} failed: {type(error).__name__}: {error}')


@dataclass(frozen=True)
class IdentificationFailure(Failure):
    """The vibration window holds nothing to identify (too short at one thrust, a dead
    sensor): a fact of the data, not an error of the engine."""


@dataclass(frozen=True)
class WorkerLost(Failure):
    """The engine process died or was ended in the middle of a job (killed, out of memory):
    no answer of the engine's, so the job is retried on a fresh process (``RETRY_DELAYS``)."""


# Seconds before each retry of a job whose engine process died; after the last, the job is
# given up for its configuration until a ~/critical_load request or a new configuration.
RETRY_DELAYS = (0.1, 1.0, 4.0)


@dataclass(frozen=True)
class Fault:
    """A job of the current configuration whose engine process died: how often, the latest
    reason, and the steady time (s) its next attempt waits for."""

    attempts: int
    failure: WorkerLost
    retry_at: float

    def describe(self, running: bool, now: float) -> str:
        """The fault and what happens next, in words."""
        if running:
            then = f'retry {self.attempts} of {len(RETRY_DELAYS)} running'
        else:
            wait = max(0.0, self.retry_at - now)
            then = f'retry {self.attempts} of {len(RETRY_DELAYS)} in {wait:.1f} s'
        return f'{self.failure.reason}; {then}'


@dataclass(frozen=True)
class Outputs:
    """What the monitor publishes at one moment.

    Attributes
    ----------
    margin : float
        1 - thrust / critical thrust; NaN when not known (no model, no fresh thrust).
    state : str
        ``stable``, ``flutter``, ``divergence`` or ``unknown``.
    critical_thrust : float
        First critical thrust, N; ``inf`` when stable up to the searched load; NaN without a
        valid model.
    level : Level
        Diagnostics level.
    message : str
        Diagnostics summary, one or more sentences.
    situation : str
        Which row of the output contract applies (a key without numbers, for change
        detection): ``no model``, ``rebuilding``, ``no thrust``, ``stale``, ``engine failure``,
        ``beyond range``, ``beyond cap``, ``unstable``, ``restabilised``, ``low margin``,
        ``past worst case``, ``stable``, ``worker retry`` (the engine process of the job the
        outputs wait for died; the job is retried).
    critical_thrust_worst : float
        Worst-case first critical thrust over the uncertain parameters and the configuration
        as given, N, so never above a finite ``critical_thrust`` found within the worst
        case's searched load; while an identification is in use, over its box and the
        vehicle with the identified damping instead, so never above a finite
        ``critical_thrust_identified`` (which damping can put above ``critical_thrust``);
        ``inf`` when every case is stable up to that load; NaN while the worst case of the
        current configuration is not known (no model, not computed yet, failed).
    margin_worst : float
        1 - thrust / ``critical_thrust_worst`` (the worst case's searched thrust standing in
        for ``inf``); NaN when either is not known.
    critical_thrust_identified : float
        First critical thrust of the vehicle with its identified damping, N (``inf`` when
        stable up to the searched load); NaN unless an identification is in use
        (``IdentificationStatus.used``).
    margin_identified : float
        1 - thrust / ``critical_thrust_identified``; NaN when either is not known.
    identification : str
        The identification row (``IdentificationStatus.situation``); its level joins
        ``level`` and its message ``message``.
    """

    margin: float
    state: str
    critical_thrust: float
    level: Level
    message: str
    situation: str
    critical_thrust_worst: float = math.nan
    margin_worst: float = math.nan
    critical_thrust_identified: float = math.nan
    margin_identified: float = math.nan
    identification: str = 'off'


@dataclass(frozen=True)
class Identified:
    """The newest identification of the hull: a ``WindowIdentification`` or the Failure,
    numbered (``serial``), with the stamp its window ends at and the steady time its newest
    sample arrived (the identification's age counts from there)."""

    serial: int
    found: Any
    end_s: float
    arrived_at: float


@dataclass(frozen=True)
class UsedIdentification:
    """An identification the outputs may use: the updated vehicle (identified damping),
    the worst case's box over it (the identified damping intervals in place of the
    ``uncertainty.*`` damping ranges) and its critical thrust (N, ``inf`` when stable up to
    the searched load)."""

    serial: int
    updated: Vehicle
    ranges: PhysicalRanges
    critical_thrust: float


@dataclass(frozen=True)
class IdentificationStatus:
    """The identification row that applies (``situation``: ``off``, ``no vibration data``,
    ``too little data``, ``identifying``, ``identification failed``, ``identification
    stale``, ``model mismatch``, ``extrapolation disagrees``, ``identified``), its level and
    message, and the identification the outputs use (None: their identified values are
    NaN)."""

    situation: str
    level: Level
    message: str
    used: UsedIdentification | None = None


@dataclass(frozen=True)
class Job:
    """One piece of engine work for configuration ``generation``; ``run`` is pure.

    Attributes
    ----------
    kind : str
        ``rebuild`` or the name of a ``DEFERRED`` task.
    generation : int
        The configuration it was made for.
    vehicle : Vehicle
        The configuration.
    settings : ModelSettings
        How to model and search it (for the window search: the p_max to search to).
    assessment : Assessment or None
        The committed assessment a deferred task starts from.
    ranges : PhysicalRanges
        The uncertain parameters (SI), for the worst case.
    data : object
        What else the job works on: an identification's ``IdentificationInput``.
    inline : bool
        Cheap enough for the thread that answers thrust: a rebuild the engine answers with
        the reduced model (not the full one, which a payload beyond the reduced model's
        checked range also gets) of an undamped column, on an element count whose bare-beam
        modes this process holds already (``MonitorCore._cheap``). Where a damped answer of
        the reduced model fails its check (the first model is built inline whatever it
        costs), the inline rebuild answers with an ``Escalation`` and the full model is
        built on the worker.
    """

    kind: str
    generation: int
    vehicle: Vehicle
    settings: ModelSettings
    assessment: Assessment | None = None
    ranges: PhysicalRanges = PhysicalRanges()
    inline: bool = False
    data: Any = None

    def prepare(self) -> None:
        """What a rebuild computes once per element count and process (the bare beam's
        modes), apart from the job's own time; never raises (``run`` reports a failure)."""
        preparation = rebuild_preparation(self.settings) if self.kind == 'rebuild' else None
        if preparation is not None:
            try:
                preparation()
            except Exception:  # noqa: B902 - run meets it again and reports it
                pass

    def run(self) -> Any:
        """The engine's answer, or a Failure with the reason; never raises."""
        try:
            if self.kind == 'rebuild':
                # Outside the build time, which then tells what the next rebuild costs
                # (MonitorCore._cheap).
                self.prepare()
                # Inline, the full model's search would hold up the thread answering thrust.
                return assess(self.vehicle, self.settings, windows=False, full=not self.inline)
            return DEFERRED[self.kind].run(self)
        except UntrustedReduction as why:
            return Escalation(str(why))
        except Exception as error:  # noqa: B902 - the engine's failure becomes a value
            return Failure.of(job_name(self.kind), error)


def _windows(job: Job) -> Assessment:
    a = job.assessment
    if job.settings.p_max == a.result.p_max:
        return a.with_windows()
    # Beyond the searched range: a search to the larger p_max on a fresh model (it is the
    # same configuration, so the critical thrust agrees within the search's tolerance).
    return assess(job.vehicle, job.settings, windows=True)


def _worst_case(job: Job) -> VehicleWorstCase:
    ranges = job.ranges
    if math.isinf(job.vehicle.support_stiffness):
        # A rigid support has no stiffness to be uncertain about (as support.stiffness is
        # ignored while support.rigid holds).
        ranges = replace(ranges, support_stiffness=None)
    return vehicle_worst_case(job.vehicle, ranges, job.settings)


def _sensitivity(job: Job) -> Sensitivity:
    return sensitivities(job.vehicle, job.settings)


@dataclass(frozen=True)
class IdentificationInput:
    """An identification's window and how to cut and identify it."""

    window: WindowData
    thrust_band_n: float
    modes: int


@dataclass(frozen=True)
class WindowIdentification:
    """What the identification of one window found (``measure.identification``)."""

    result: RecordIdentification
    pieces: Pieces


def _identify(job: Job) -> WindowIdentification | IdentificationFailure:
    given: IdentificationInput = job.data
    try:
        pieces = window_pieces(given.window, given.thrust_band_n)
        result = identify_segments(
            job.vehicle,
            given.window.positions_m,
            pieces.segments,
            job.settings,
            modes=given.modes,
            worst_case=False,
        )
    except RecordError as why:
        return IdentificationFailure(f'identification failed: {why}')
    return WindowIdentification(result, pieces)


@dataclass(frozen=True)
class Deferred:
    """A deferred computation: run once per configuration, off the thread that answers
    thrust, its result kept in ``MonitorCore.results`` under ``kind``.

    Attributes
    ----------
    kind : str
        Its name in ``results``, ``Job.kind`` and the ``deferred_running`` diagnostics key.
    label : str
        How messages name it ('the worst case failed: ...').
    run : callable
        The engine's work for a ``Job``; pure.
    section : str or None
        The key of its result in the service answer (``report``); None for one that
        completes the Assessment instead.
    to_json : callable or None
        Its result as JSON, given the thrust (N) where one is known, else None.
    on_request : bool
        Started at once by a ~/critical_load request (the identification's tasks follow
        their data instead).
    """

    kind: str
    label: str
    run: Callable[[Job], Any]
    section: str | None = None
    to_json: Callable[[Any, float | None], dict[str, Any]] | None = None
    on_request: bool = True

    def start(self, core: MonitorCore, now: float, held: bool) -> ModelSettings | None:
        """The settings to run with now for the current configuration; None when there is
        nothing to do or it is not due yet. Due once the configuration has held (``held``,
        which a retry passes as its first attempt was due), or when asked for."""
        return core.settings if held or self.kind in core.urgent else None

    def job(self, core: MonitorCore, now: float, settings: ModelSettings) -> Job:
        """The job for the current configuration (``start`` said it is due)."""
        return Job(
            self.kind, core.generation, core.vehicle, settings, core.assessment, core.ranges
        )

    def commit(self, core: MonitorCore, job: Job, result: Any) -> None:
        """Keep the current configuration's result (or Failure: it is not retried)."""
        core.results[self.kind] = result


@dataclass(frozen=True)
class _Windows(Deferred):
    """The complete window sequence, or its extension to a thrust beyond the searched range:
    it completes the committed Assessment instead of keeping a result of its own."""

    def start(self, core: MonitorCore, now: float, held: bool) -> ModelSettings | None:
        # The state beyond the searched range (or past the first critical thrust) needs the
        # windows at once.
        fresh = core.fresh(now)
        extension = core.extension() if fresh else None
        if extension is not None:
            return replace(core.settings, p_max=extension)
        a = core.assessment
        if a.complete:
            return None
        past = fresh and core.thrust >= a.critical_thrust
        return super().start(core, now, held or past)

    def commit(self, core: MonitorCore, job: Job, result: Any) -> None:
        if isinstance(result, Failure):
            core.results[self.kind] = result
        # An extension found for an older thrust may cover less than a newer thrust needs;
        # the next deferred_job extends again.
        elif result.result.p_max >= core.assessment.result.p_max:
            core.assessment = result


@dataclass(frozen=True)
class _Identification(Deferred):
    """The identification of the vibration window: due whenever the window's newest
    stamps pass the next window end (``MonitorCore.identification_due``), not once per
    configuration; its result belongs to the hull (``MonitorCore.identified``)."""

    def start(self, core: MonitorCore, now: float, held: bool) -> ModelSettings | None:
        return core.settings if core.identification_due() is not None else None

    def job(self, core: MonitorCore, now: float, settings: ModelSettings) -> Job:
        return core.identification_job(settings)

    def commit(self, core: MonitorCore, job: Job, result: Any) -> None:
        raise AssertionError('an identification is committed by MonitorCore.commit')


@dataclass(frozen=True)
class _IdentifiedWorstCase(Deferred):
    """The worst case over the identified damping intervals (with the other
    ``uncertainty.*`` ranges) on the updated vehicle: due at once for each new usable
    identification while ``identification.use`` holds."""

    def start(self, core: MonitorCore, now: float, held: bool) -> ModelSettings | None:
        used = core.identification_used(now)
        if used is None:
            return None
        known = core.identified_worst
        current = known is not None and known[0] == used.serial and known[1] == used.ranges
        return None if current else core.settings

    def job(self, core: MonitorCore, now: float, settings: ModelSettings) -> Job:
        used = core.identification_used(now)
        return Job(
            self.kind,
            core.generation,
            used.updated,
            settings,
            core.assessment,
            used.ranges,
            data=used.serial,
        )

    def commit(self, core: MonitorCore, job: Job, result: Any) -> None:
        # For the identification it was made for (``Job.data``), over its box.
        core.identified_worst = (job.data, job.ranges, result)


WINDOWS = _Windows('windows', 'stability windows', _windows)
WORST_CASE = Deferred(
    'worst_case',
    'worst case',
    _worst_case,
    'robust',
    lambda worst, thrust: with_reasons(worst.to_dict(thrust), worst.p_max, 'no fresh thrust'),
)
SENSITIVITY = Deferred(
    'sensitivity', 'sensitivities', _sensitivity, 'sensitivity', lambda s, _: s.to_dict()
)
IDENTIFICATION = _Identification('identification', 'identification', _identify, on_request=False)
WORST_IDENTIFIED = _IdentifiedWorstCase(
    'worst_identified', 'identified worst case', _worst_case, on_request=False
)
# The deferred computations, in this order of priority.
DEFERRED: dict[str, Deferred] = {
    task.kind: task
    for task in (WINDOWS, WORST_CASE, IDENTIFICATION, WORST_IDENTIFIED, SENSITIVITY)
}


# The Vehicle's field that each PhysicalRanges field varies.
_RANGED_FIELDS = {
    'internal_damping_time': 'retardation_time',
    'external_damping': 'external_damping',
    'foundation_stiffness': 'foundation_stiffness',
    'support_stiffness': 'support_stiffness',
    'payload_mass': 'payload_mass',
}


def _holds(
    outer: PhysicalRanges, outer_vehicle: Vehicle, inner: PhysicalRanges, inner_vehicle: Vehicle
) -> bool:
    """Whether the box ``outer`` about ``outer_vehicle`` holds ``inner`` about
    ``inner_vehicle`` (a field without a range is the vehicle's own value), the two vehicles
    alike in every field no range varies."""
    ranged = set(_RANGED_FIELDS.values())
    for field in dataclass_fields(Vehicle):
        if field.name not in ranged and getattr(outer_vehicle, field.name) != getattr(
            inner_vehicle, field.name
        ):
            return False
    for name, field_name in _RANGED_FIELDS.items():
        own_outer = getattr(outer_vehicle, field_name)
        own_inner = getattr(inner_vehicle, field_name)
        low_o, high_o = getattr(outer, name) or (own_outer, own_outer)
        low_i, high_i = getattr(inner, name) or (own_inner, own_inner)
        if low_i < low_o or high_i > high_o:
            return False
    return True


def rebuild_preparation(settings: ModelSettings | None) -> Callable[[], None] | None:
    """What a rebuild worker's engine process computes before its first job (picklable):
    the bare beam's modes of ``settings``' element count (``Job.prepare``), so that the
    first rebuild sent to the worker does not wait for them; None without reduced settings."""
    if settings is None or settings.modes is None:
        return None
    return functools.partial(prepare_reduction, settings.elements)


def job_name(kind: str) -> str:
    """How messages name a job of ``kind``."""
    return 'model rebuild' if kind == 'rebuild' else DEFERRED[kind].label


def _with_topic_payload(vehicle: Vehicle, fields: Mapping[str, float]) -> Vehicle:
    """``vehicle`` with payload fields received on topics; a ValueError says what is wrong in
    words ('payload position 6.5 m is off the hull'), not in the Vehicle's field names."""
    try:
        return vehicle.with_payload(**fields)
    except FieldError as error:
        raise ValueError(f'{error.field.replace("_", " ")} {error.detail}') from None


def _kilonewtons(thrust: float) -> str:
    return f'{significant(thrust / 1e3, 5)} kN'


def _sentence(text: str) -> str:
    return text[:1].upper() + text[1:]


class ThrustLoss:
    """Messages lost before the node, from gaps in the publisher's sequence numbers.

    rclpy's message info carries the publication sequence number but not the publisher's
    identity, so gaps are counted only while ``thrust`` has exactly one publisher (no count
    per publisher is possible). While several are matched their numbers interleave, and
    nothing is counted: from the first such moment until the node restarts, ``lost`` is a
    lower bound and ``describe`` says so. ``lost`` never decreases.
    """

    def __init__(self) -> None:
        self.lost = 0
        self.publishers = 1
        self.last_sequence: int | None = None
        # The most publishers matched at once while the count could not be kept (0: kept).
        self.uncounted = 0
        self.unnumbered = False  # messages came without sequence numbers

    def seen(self, sequence: int | None) -> None:
        """Account for one message with publication sequence number ``sequence``."""
        if sequence is None or sequence <= 0:  # the middleware gave none
            self.unnumbered = True
            return
        last = self.last_sequence
        if last is not None and sequence > last + 1 and self.publishers == 1:
            self.lost += sequence - last - 1
        # A smaller number is a new (restarted) publisher: start again from it.
        self.last_sequence = sequence

    def set_publishers(self, count: int) -> None:
        if count != self.publishers:
            self.last_sequence = None
        if count > 1:
            self.uncounted = max(self.uncounted, count)
        self.publishers = count

    @property
    def exact(self) -> bool:
        """Whether ``lost`` is the count, not only a lower bound of it."""
        return not self.uncounted and not self.unnumbered

    def describe(self) -> str:
        if self.exact:
            return str(self.lost)
        if self.unnumbered:
            why = 'messages came without publication sequence numbers'
        else:
            when = 'while' if self.publishers > 1 else 'since'
            why = (
                f'not counted {when} {self.uncounted} publishers were matched: message info '
                f'names no publisher, so their sequence numbers interleave'
            )
        return f'at least {self.lost} ({why})'


class MonitorCore:
    """The monitor's knowledge and the rules that turn it into outputs.

    Parameters
    ----------
    values : Mapping
        The parameter values ROS holds (every name of ``params.PARAMETERS``).
    name : str
        The node's fully qualified name, for the diagnostics status name and messages.
    startup_errors : sequence of str
        Problems found while declaring the parameters (the node then starts without a model).
    now : float
        Steady time of the start, s: the first configuration holds from then.
    """

    def __init__(
        self,
        values: Mapping[str, Any],
        name: str = '/' + params.NODE_NAME,
        startup_errors: tuple[str, ...] = (),
        now: float = 0.0,
    ) -> None:
        self.name = name
        self.parameters = dict(values)
        self.payload_override: dict[str, float] = {}  # payload fields received on topics
        self.generation = 0
        self.vehicle: Vehicle | None = None  # the wanted configuration
        self._reduced_for: tuple[Vehicle | None, bool] = (None, False)
        self.settings: ModelSettings | None = None
        self.ranges = PhysicalRanges()  # its uncertain parameters
        self.assessment: Assessment | None = None  # committed, for assessed_generation
        self.assessed_generation: int | None = None
        self.problem: str | None = None  # why there is no valid configuration
        self.rebuild_failure: Failure | None = None  # of the current generation
        self.rebuild_running = False  # a rebuild job of the current generation is out
        self.rebuilds = 0
        self.last_rebuild_seconds: float | None = None
        self.last_rebuild_cpu_seconds: float | None = None  # its processor time
        # For ``_cheap``: the settings of the newest measured reduced rebuild, its processor
        # time and how long the newest WALL_SAMPLES on those settings held the thread (s).
        self._rebuild_cost: tuple[ModelSettings, float, tuple[float, ...]] | None = None
        self.changed_at = -math.inf  # steady time of the current generation
        # Deferred results of the current generation (a Failure of the engine is not
        # retried), and which were asked for at once (the service, a thrust that needs them).
        self.results: dict[str, Any] = {}
        self.urgent: set[str] = set()
        # The generation of each kind of deferred job out on the worker; one of an older
        # generation is being abandoned and holds back no job of the current one.
        self.out: dict[str, int] = {}
        # Jobs of the current generation whose engine process died, by kind ('rebuild' too).
        self.faults: dict[str, Fault] = {}
        self.thrust: float | None = None
        self.thrust_at: float | None = None  # steady time of the latest thrust
        self.thrust_messages = 0
        self.thrust_loss = ThrustLoss()
        self.rejected = {'thrust': 0, 'payload': 0, 'vibration': 0, 'parameters': 0}
        self.engine_errors = 0
        self.last_engine_error: str | None = None
        self.published_state: str | None = None
        # The state at the latest thrust (beyond the first critical one and before the
        # windows it is an eigenproblem), reused while the thrust and the assessment repeat;
        # a failure there is counted once for them.
        self._state_cache: tuple[Assessment, float, State | Failure] | None = None
        # What the accelerometers told of the hull (``vibration.*``, read-only parameters).
        # Read-only parameters: accelerometers valid at the start are kept (whatever else
        # is wrong, and later repaired); invalid ones are a startup problem, and none.
        self.window: VibrationWindow | None = None
        self.vibration_problem: str | None = None  # why the accelerometers are not taken
        try:
            checked = {
                name: params.SPECS[name].check(self.parameters[name])
                for name in ('vibration.topics', 'vibration.positions')
            }
            params.check_vibration({**self.parameters, **checked})
            positions = checked['vibration.positions']
            self.window = VibrationWindow(positions) if positions else None
        except (KeyError, ValueError, TypeError) as error:
            # The stability monitoring goes on without them.
            self.vibration_problem = str(error)
        self._window_since = now  # steady time the window (re)started
        self._sample_at: float | None = None  # steady time of the newest sample taken
        self._next_end: float | None = None  # sample stamp the next identification ends at
        self._restarts_seen = 0
        self._identification_out: tuple[float, float] | None = None  # (end stamp, arrival)
        self.identified: Identified | None = None  # the newest for this hull
        self.identifications = 0
        self._status_cache: tuple[Identified, Any, IdentificationStatus] | None = None
        # (serial, box, VehicleWorstCase or Failure) of the newest identified worst case.
        self.identified_worst: tuple[int, PhysicalRanges, Any] | None = None
        if startup_errors:
            self.problem = '; '.join(startup_errors)
        else:
            self._configure(now)
        # The configuration the node starts with, whose first model no thrust or parameter
        # request waits for yet (``_cheap``); None when it starts without a valid one.
        self._first_generation = self.generation if self.vehicle is not None else None

    # Parameters -----------------------------------------------------------------------------

    @property
    def status_name(self) -> str:
        return f'{self.name}: stability'

    @property
    def model_running(self) -> bool:
        return self.assessment is not None and self.assessed_generation == self.generation

    @property
    def shown(self) -> Assessment | None:
        """The assessment the outputs describe: the current configuration's or, while a
        reduced-model rebuild is out or waits for its paced turn, the newest one of the same
        reduced model (a configuration superseded since); None while no model can be shown:
        a full-model rebuild (far longer), a failed rebuild, or one whose engine process
        died and waits for its retry (which may take seconds)."""
        if self.model_running:
            return self.assessment
        a, settings = self.assessment, self.settings
        if (
            a is not None
            and self.rebuild_failure is None
            and 'rebuild' not in self.faults
            and self._reduced_rebuild()
            and a.model.kind == 'reduced'
            and a.model.elements == settings.elements
            and a.model.modes in _reduced_modes(settings)
        ):
            return a
        return None

    def _reduced_rebuild(self) -> bool:
        """Does the wanted configuration get the reduced model? Decided once per vehicle:
        ``shown`` asks on every thrust."""
        vehicle, settings = self.vehicle, self.settings
        if vehicle is None or settings is None or settings.modes is None:
            return False
        if self._reduced_for[0] is not vehicle:
            self._reduced_for = (vehicle, not untrusted_reason(vehicle.column()))
        return self._reduced_for[1]

    def check_parameters(self, changes: Mapping[str, Any]) -> Failure | None:
        """Whether a parameter change may be stored (ROS's on-set hook); no side effects.

        While a model runs, the whole resulting set must be valid, so the running model never
        gives way to an invalid one. While none runs, each change valid on its own is taken,
        so that two related bad values can be repaired one at a time.
        """
        owned = {name: value for name, value in changes.items() if name in params.SPECS}
        if not owned:
            return None
        try:
            for name, value in owned.items():
                params.SPECS[name].check(value)
            if self.model_running:
                self._candidate({**self.parameters, **owned}, owned)
        except ValueError as error:
            return Failure(f'{error}; {self.what_keeps_running()}')
        return None

    def what_keeps_running(self) -> str:
        """What a refused parameter change leaves in place, in words that follow a refusal."""
        if self.model_running:
            return 'the current model keeps running'
        return f'no model is running ({self.problem or "the rebuild is pending"})'

    def apply_parameters(self, changes: Mapping[str, Any], now: float) -> None:
        """Store a change ROS accepted (post-set hook) and configure the model if valid."""
        owned = {name: value for name, value in changes.items() if name in params.SPECS}
        self.parameters.update(owned)
        if owned.keys() & {'identification.window', 'identification.period'}:
            self._next_end = None  # the window ends follow from the samples held
        for field, name in PAYLOAD_FIELDS.items():
            if name in owned:  # a payload.* parameter replaces that field only
                self.payload_override.pop(field, None)
        if any(name.startswith(MODEL_PREFIXES) for name in owned) or self.vehicle is None:
            self._configure(now)

    def _candidate(
        self, values: Mapping[str, Any], changed: Mapping[str, Any] = {}
    ) -> tuple[Vehicle, ModelSettings, PhysicalRanges]:
        """The vehicle (with the payload received on topics), settings and uncertain ranges;
        ValueError if bad."""
        values = params.validate(values, accelerometers=False)  # see self.window
        vehicle = params.vehicle_from(values)
        override = {
            field: value
            for field, value in self.payload_override.items()
            if PAYLOAD_FIELDS[field] not in changed
        }
        if override:
            vehicle = _with_topic_payload(vehicle, override)
        check_column(vehicle.column(), 'of the vehicle.*, payload.* and support.* values')
        ranges = params.checked_ranges(vehicle, values)
        return vehicle, params.model_settings_from(values), ranges

    def _configure(self, now: float) -> None:
        try:
            vehicle, settings, ranges = self._candidate(self.parameters)
        except ValueError as error:
            self.problem = str(error)
            self.vehicle = self.settings = None
            self._new_generation(now)
            return
        self.problem = None
        if vehicle == self.vehicle and settings == self.settings:
            if ranges != self.ranges:
                # The same model: it keeps running, only the worst case is computed anew.
                running = self.model_running
                self.ranges = ranges
                self._new_generation(now)
                if running:
                    self.assessed_generation = self.generation
            return
        if vehicle != self.vehicle:
            self._new_hull(now)
        elif settings != self.settings:
            self._new_model()
        self.vehicle, self.settings, self.ranges = vehicle, settings, ranges
        self._new_generation(now)

    def _new_hull(self, now: float) -> None:
        """Another vehicle: what was identified belongs to the one before."""
        if self.window is not None:
            self.window.clear()
        self._window_since = now
        self._new_model()

    def _new_model(self) -> None:
        """Other model settings of the same hull (or another hull): what was identified
        was computed on the model before; the samples held are identified again at once."""
        self._next_end = None
        self._identification_out = None
        self.identified = None
        self.identified_worst = None

    def _new_generation(self, now: float) -> None:
        self.generation += 1
        self.changed_at = now
        self.rebuild_failure = None
        self.rebuild_running = False
        self.results = {}
        self.urgent = set()
        self.faults = {}

    @property
    def running(self) -> set[str]:
        """The kinds of deferred job out for the current configuration."""
        return {kind for kind, generation in self.out.items() if generation == self.generation}

    # Inputs ---------------------------------------------------------------------------------

    def on_thrust(self, thrust: float, now: float, sequence: int | None = None) -> str | None:
        """Take a thrust message (N); return why it was rejected, or None."""
        self.thrust_loss.seen(sequence)
        if not math.isfinite(thrust):
            self.rejected['thrust'] += 1
            return f'thrust {thrust!r} N is not finite'
        if abs(thrust) > MAX_THRUST_N:
            self.rejected['thrust'] += 1
            return (
                f'thrust {significant(thrust)} N is beyond the largest thrust taken, '
                f'{significant(MAX_THRUST_N)} N in magnitude'
            )
        self.thrust = thrust
        self.thrust_at = now
        self.thrust_messages += 1
        return None

    def on_payload(self, now: float, **fields: float) -> str | None:
        """Take payload fields from a topic (``mass`` kg, ``position`` m, ``rotary_inertia``
        kg m^2); return why they were rejected, or None. They obey the payload.* ranges."""
        moved = None
        try:
            for field, value in fields.items():
                params.SPECS[PAYLOAD_FIELDS[field]].check(value)
            if self.vehicle is not None:
                moved = _with_topic_payload(self.vehicle, fields)  # on the hull
                check_column(moved.column(), 'with this payload')
        except ValueError as error:
            self.rejected['payload'] += 1
            return str(error)
        self.payload_override.update(fields)
        if moved is not None and moved != self.vehicle:
            self._new_hull(now)
            self.vehicle = moved
            self._new_generation(now)
        return None

    def on_vibration(self, sensor: int, stamp: float, value: float, now: float) -> str | None:
        """Take one accelerometer sample: the index of its ``vibration.topics`` entry, its
        stamp (s, the sensor's clock), lateral acceleration (m/s^2), steady time ``now``;
        return why it was rejected, or None. It pairs with the latest thrust if fresh."""
        window = self.window
        if window is None:
            return None
        thrust = self.thrust if self.fresh(now) else math.nan
        keep = self.parameters['identification.window'] + self.parameters['identification.period']
        refused = window.add(
            sensor, stamp, value, math.nan if thrust is None else thrust, now, keep
        )
        if refused is not None:
            self.rejected['vibration'] += 1
        else:
            self._sample_at = now
        return refused

    # Identification -------------------------------------------------------------------------

    def identification_due(self) -> float | None:
        """The stamp (s) the identification due now ends at; None when none is due: no
        model, one out already, or the window not yet past its next end. The first waits
        until ``identification.window`` is full; later ones follow every
        ``identification.period`` of stamps (skipping to the newest when the samples came
        faster than the worker could follow)."""
        window = self.window
        if window is None or not self.model_running or self._identification_out is not None:
            return None
        length = self.parameters['identification.window']
        period = self.parameters['identification.period']
        if window.counts['restarts'] != self._restarts_seen:
            # The sensors' clock started again: so does the count of window ends.
            self._restarts_seen = window.counts['restarts']
            self._next_end = None
        newest = window.newest
        if window.first_stamp is None or window.span() < length:
            return None
        if self._next_end is None:
            self._next_end = window.oldest + length
        if newest < self._next_end:
            return None
        behind = math.floor((newest - self._next_end) / period)
        return self._next_end + behind * period

    def identification_job(self, settings: ModelSettings) -> Job:
        end = self.identification_due()
        window = self.window
        length = self.parameters['identification.window']
        self._identification_out = (end, window.arrived_at)
        self._next_end = end + self.parameters['identification.period']
        a = self.assessment
        given = IdentificationInput(
            window.data(end - length, end),
            self.parameters['identification.thrust_band'] * a.bound_thrust,
            self.parameters['identification.modes'],
        )
        return Job(IDENTIFICATION.kind, self.generation, self.vehicle, settings, a, data=given)

    def _commit_identification_job(self, job: Job, result: Any, now: float) -> bool:
        out, self._identification_out = self._identification_out, None
        if job.vehicle != self.vehicle or out is None:
            return False  # another hull since, or its window was started again
        if job.generation != self.generation:
            # The same hull under another configuration (uncertainty.*): identify again.
            self._next_end = out[0]
            return False
        # A lost engine process is a failed identification too; the next window tries again.
        if isinstance(result, Failure) and not isinstance(result, IdentificationFailure):
            self.failed(result)
        self.identifications += 1
        self.identified = Identified(self.identifications, result, out[0], out[1])
        return True

    def identification_used(self, now: float) -> UsedIdentification | None:
        """The identification the worst case takes its damping intervals from: the newest,
        if it succeeded, is not stale and matches the model, while ``identification.use``
        holds; else None."""
        if not self.parameters['identification.use']:
            return None
        return self.identification_status(now).used

    def identification_status(self, now: float) -> IdentificationStatus:
        """Which row of the identification contract applies (doc/node.md)."""
        window = self.window
        if self.vibration_problem is not None:
            return IdentificationStatus(
                'vibration refused',
                Level.WARN,
                f'Vibration input off: {self.vibration_problem}; vibration.* are read-only: '
                f'restart the node with corrected values.',
            )
        if window is None:
            return IdentificationStatus('off', Level.OK, '')
        p = self.parameters
        stale_after = p['identification.stale_after']
        running = self._identification_out is not None
        found = self.identified
        if found is None:
            if running:
                return IdentificationStatus(
                    'identifying',
                    Level.OK,
                    'Identifying the hull from its first vibration window.',
                )
            waited = now - self._window_since
            flowing = self._sample_at is not None and now - self._sample_at < NO_DATA_AFTER
            if window.first_stamp is None and not flowing:
                if self._sample_at is not None:
                    waited = min(waited, now - self._sample_at)
                level = Level.WARN if waited > stale_after else Level.OK
                return IdentificationStatus(
                    'no vibration data',
                    level,
                    f'No vibration data for {waited:.0f} s on {len(window.positions_m)} '
                    f'accelerometer topic(s).',
                )
            silent = [
                topic
                for topic, count in zip(p['vibration.topics'], window.sample_counts())
                if count == 0 and window.first_stamp is not None
            ]
            if silent:
                # The others have filled a window meanwhile: this one is dead, not late.
                level = Level.WARN if waited > p['identification.window'] else Level.OK
                return IdentificationStatus(
                    'too little data',
                    level,
                    f'No vibration data for {waited:.0f} s from {", ".join(silent)}: the '
                    f'window fills only with every accelerometer.',
                )
            return IdentificationStatus(
                'too little data',
                Level.OK,
                f'Vibration for {window.span():.0f} s of the {p["identification.window"]:g} s '
                f'window; identifying once it is full.',
            )
        age = now - found.arrived_at
        if age > stale_after:
            return IdentificationStatus(
                'identification stale',
                Level.WARN,
                f'Identification stale: its newest sample arrived {age:.0f} s ago (stale after '
                f'{stale_after:g} s).',
            )
        # What follows depends on the identification and the parameters only, and is asked
        # on every thrust: kept until either changes.
        settings = (self.ranges, p['identification.frequency_tolerance'])
        cached = self._status_cache
        if cached is None or cached[0] is not found or cached[1] != settings:
            cached = self._status_cache = (found, settings, self._identified_status(found))
        return cached[2]

    def _identified_status(self, found: Identified) -> IdentificationStatus:
        p = self.parameters
        if isinstance(found.found, Failure):
            return IdentificationStatus(
                'identification failed',
                Level.WARN,
                f'{_sentence(found.found.reason)}.',
            )
        result = found.found.result
        if result.fit is None or result.updated is None:
            return IdentificationStatus(
                'identification failed',
                Level.WARN,
                f'Identification failed: no damping identified: {result.fit_reason}.',
            )
        mismatch = result.mismatch(p['identification.frequency_tolerance'])
        if mismatch is not None:
            return IdentificationStatus(
                'model mismatch',
                Level.WARN,
                f'Model does not match the hull: mode {mismatch.mode + 1} measured '
                f'{significant(mismatch.measured_hz, 3)} Hz, model '
                f'{significant(mismatch.model_hz, 3)} Hz (at thrust '
                f'{_kilonewtons(mismatch.thrust_n)}).',
            )
        critical = result.critical_thrust_n
        try:
            ranges = identified_ranges(result.updated, result.fit, self.ranges)
        except ValueError as error:
            # Intervals the worst case cannot take (the fit refuses unbounded ones already).
            return IdentificationStatus(
                'identification failed',
                Level.WARN,
                f'Identification failed: the identified intervals cannot bound the worst '
                f'case: {error}.',
            )
        used = UsedIdentification(found.serial, result.updated, ranges, critical)
        band = result.extrapolation
        fit = result.fit
        what = (
            f'internal damping time {significant(fit.internal_damping_time.value, 3)} s, '
            f'external damping {significant(fit.external_damping.value, 3)} N s/m^2'
        )
        if band.value is not None and math.isfinite(critical) and band.kind == result.mode:
            below = critical < band.low
            above = band.high is not None and critical > band.high
            if below or above:
                high = 'open' if band.high is None else _kilonewtons(band.high)
                return IdentificationStatus(
                    'extrapolation disagrees',
                    Level.WARN,
                    f'The vibration trend puts the {band.kind} thrust at '
                    f'{_kilonewtons(band.value)} ({_kilonewtons(band.low)} to {high}), the '
                    f'identified model at {_kilonewtons(critical)}: the model may miss what '
                    f'the hull does.',
                    used,
                )
        return IdentificationStatus(
            'identified',
            Level.OK,
            f'Identified {what}; identified critical thrust '
            + (_kilonewtons(critical) if math.isfinite(critical) else 'beyond the searched range')
            + '.',
            used,
        )

    # Engine jobs ----------------------------------------------------------------------------

    def rebuild_job(self, now: float = math.inf) -> Job | None:
        """The rebuild the current configuration needs, if any is not out already; one whose
        engine process died waits for its retry time (steady time ``now``, s)."""
        if (
            self.vehicle is None
            or self.model_running
            or self.rebuild_running
            or self.rebuild_failure is not None
            or self._waiting('rebuild', now)
        ):
            return None
        self.rebuild_running = True
        return Job(
            'rebuild',
            self.generation,
            self.vehicle,
            self.settings,
            inline=self._reduced_rebuild() and self._cheap(),
        )

    def _cheap(self) -> bool:
        """Whether the wanted configuration's reduced rebuild costs about a millisecond here.

        The bare beam's modes of a new element count, a damped column's search and its check
        on more modes (many eigenproblems of the state-space model instead of one real one
        per load), many modes or a stiff support (a longer search) all cost far more than a
        millisecond (doc/benchmarks.md): such a rebuild goes to the worker. Which undamped
        rebuild is cheap is measured, not guessed: the newest rebuild on the same model
        settings cost at most ``INLINE_BUDGET`` (a new setting's first rebuild runs on the
        worker). Its cost is its processor time (``Assessment.cpu_seconds``), not its wall
        time: a rebuild that other processes preempted once is no dearer, and sending the
        next ones to the worker (a process at lower priority, on the same busy machine) would
        only make them later. What thrust waits for is the wall time, though: a rebuild
        cheap in processor time that a busy machine stretches again and again, the median of
        the newest ``WALL_SAMPLES`` beyond ``THRUST_WAIT``, goes to the worker too. Only the
        first model of the configuration the node starts with, which no thrust waits for
        yet, is built here whatever it costs; a model repaired by a parameter request is
        built on the worker, so that the request is answered at once.
        """
        if self.assessment is None:
            return self.generation == self._first_generation
        cost = self._rebuild_cost
        if cost is None or cost[0] != self.settings:
            return False
        _, cpu, walls = cost
        return (
            cpu <= INLINE_BUDGET
            and (not walls or sorted(walls)[(len(walls) - 1) // 2] <= THRUST_WAIT)
            and reduction_ready(self.settings.elements)
            and not self.vehicle.column().damped
        )

    def deferred_job(self, now: float, hold: float) -> Job | None:
        """The next deferred job for the worker, if one is due and none of its kind is out.

        Due: at once for a thrust beyond the searched range or past the first critical thrust
        (the state there needs the windows) and for what the service asked; otherwise once
        the configuration has held for ``hold`` seconds (a streaming payload never pays).
        """
        if not self.model_running:
            return None
        held = now - self.changed_at >= hold
        running = self.running
        for kind, task in DEFERRED.items():
            if kind in self.results or kind in running or self._waiting(kind, now):
                continue
            # A retry is due whenever its first attempt was.
            settings = task.start(self, now, held or kind in self.faults)
            if settings is not None:
                self.out[kind] = self.generation
                return task.job(self, now, settings)
        return None

    def _waiting(self, kind: str, now: float) -> bool:
        fault = self.faults.get(kind)
        return fault is not None and now < fault.retry_at

    def request(self, *kinds: str) -> None:
        """Ask for deferred results at once (the service); a job given up after its engine
        process died is tried again, with its retries anew."""
        kinds = kinds or tuple(kind for kind, task in DEFERRED.items() if task.on_request)
        self.urgent.update(kinds)
        if self.identified_worst is not None and isinstance(self.identified_worst[2], WorkerLost):
            self.identified_worst = None  # tried again for the identification in use
        for kind in (*kinds, 'rebuild'):
            given_up = self.rebuild_failure if kind == 'rebuild' else self.results.get(kind)
            if isinstance(given_up, WorkerLost):
                self.faults.pop(kind, None)
                if kind == 'rebuild':
                    self.rebuild_failure = None
                else:
                    del self.results[kind]

    def _worker_lost(self, kind: str, failure: WorkerLost, now: float) -> WorkerLost | None:
        """Count a job's lost engine process and schedule its retry; return the failure to
        keep once the retries are used up, else None."""
        self.failed(failure)
        attempts = self.faults[kind].attempts + 1 if kind in self.faults else 1
        if attempts > len(RETRY_DELAYS):
            del self.faults[kind]
            return WorkerLost(
                f'{failure.reason}; given up after {len(RETRY_DELAYS)} retries (a '
                f'~/critical_load request tries again)'
            )
        self.faults[kind] = Fault(attempts, failure, now + RETRY_DELAYS[attempts - 1])
        return None

    def commit(self, job: Job, result: Any, now: float) -> bool:
        """Take a job's result if its configuration is still current; return whether taken."""
        if job.kind == 'rebuild':
            if job.generation != self.generation:
                self._superseded_rebuild(job, result)
                return False
            self.rebuild_running = False
            if isinstance(result, WorkerLost):
                self.rebuild_failure = self._worker_lost(job.kind, result, now)
                return True
            self.faults.pop(job.kind, None)
            if isinstance(result, Failure):
                self.rebuild_failure = self.failed(result)
                return True
            if isinstance(result, Escalation):
                # This vehicle gets the full model: the next rebuild goes to the worker.
                self._reduced_for = (job.vehicle, False)
                return True
            self.assessment, self.assessed_generation = result, job.generation
            self.rebuilds += 1
            self.last_rebuild_seconds = result.build_seconds
            self.last_rebuild_cpu_seconds = result.cpu_seconds
            self._measured(job, result)
            return True
        if self.out.get(job.kind) == job.generation:
            del self.out[job.kind]
        if job.kind == IDENTIFICATION.kind:
            return self._commit_identification_job(job, result, now)
        if job.generation != self.generation:
            return False
        if isinstance(result, WorkerLost):
            given_up = self._worker_lost(job.kind, result, now)
            if given_up is not None:
                DEFERRED[job.kind].commit(self, job, given_up)
            return True
        self.faults.pop(job.kind, None)
        if isinstance(result, Failure):
            self.failed(result)
        DEFERRED[job.kind].commit(self, job, result)
        return True

    def _superseded_rebuild(self, job: Job, result: Any) -> None:
        """Keep a reduced answer for a configuration superseded since as the one ``shown``
        while the current one is rebuilt, if it is newer than the one kept: under a payload
        that streams faster than a worker rebuild ends, every answer is superseded by the
        time it arrives, and the outputs then follow the newest one, as they do an inline
        rebuild's."""
        if isinstance(result, Assessment):
            self._measured(job, result)
        if (
            isinstance(result, Assessment)
            and result.model.kind == 'reduced'
            and not self.model_running
            and (self.assessed_generation is None or job.generation > self.assessed_generation)
        ):
            self.assessment, self.assessed_generation = result, job.generation

    def _measured(self, job: Job, result: Assessment) -> None:
        """Keep what a reduced rebuild cost, for the next one's choice of thread."""
        if result.model.kind == 'reduced':
            cost = self._rebuild_cost
            walls = cost[2] if cost is not None and cost[0] == job.settings else ()
            # What the thread answering thrust waited for; from the worker, whose wall time
            # is its own process's at lower priority, what it would have waited unpreempted.
            held = result.build_seconds if job.inline else result.cpu_seconds
            walls = (*walls, held)[-WALL_SAMPLES:]
            self._rebuild_cost = (job.settings, result.cpu_seconds, walls)

    def failed(self, failure: Failure) -> Failure:
        """Count a failure and keep its reason for diagnostics; return it."""
        self.engine_errors += 1
        self.last_engine_error = failure.reason
        return failure

    def extension(self) -> float | None:
        """The p_max to search to for a fresh thrust beyond the searched range, below the cap."""
        a, thrust = self.assessment, self.thrust
        if a is None or thrust is None or a.covers(thrust) or WINDOWS.kind in self.results:
            return None
        load = a.vehicle.thrust_to_load(thrust)
        if load > SEARCH_CAP:
            return None
        return min(SEARCH_CAP, EXTENSION_HEADROOM * load)

    # Outputs --------------------------------------------------------------------------------

    def thrust_age(self, now: float) -> float | None:
        """Seconds since the latest thrust, None before any."""
        return None if self.thrust_at is None else now - self.thrust_at

    def fresh(self, now: float) -> bool:
        age = self.thrust_age(now)
        timeout = self.parameters['monitor.stale_timeout']
        return age is not None and (timeout == 0.0 or age <= timeout)

    @property
    def worst_case(self) -> VehicleWorstCase | None:
        """The worst case of the current configuration, None while it is not known."""
        known = self.results.get(WORST_CASE.kind) if self.model_running else None
        return known if isinstance(known, VehicleWorstCase) else None

    def outputs(self, now: float) -> Outputs:
        """The output contract (doc/node.md) applied to what is known at steady time ``now``."""
        out = self._nominal_outputs(now)
        status = self.identification_status(now)
        out = self._with_identification(out, status)
        worst, cap = self._worst_shown(out, status)
        if worst is None or math.isnan(cap):
            return out
        # The configuration itself (with its identified damping, where that is in use) is
        # one of the cases, whether or not the box holds it, so the worst case is never above
        # its critical thrust. A box stable up to its searched thrust puts the worst case
        # above that thrust only: the margin is taken against it.
        searched = worst.searched_thrust_n
        found = worst.critical_thrust_n
        critical = min(found, cap)
        if math.isnan(out.margin):
            return replace(out, critical_thrust_worst=critical)
        bound = found if math.isfinite(found) else min(searched, critical)
        thrust = self.thrust
        margin = stability_margin(thrust, critical if math.isfinite(found) else math.inf, bound)
        out = replace(out, critical_thrust_worst=critical, margin_worst=margin)
        if out.situation not in ('stable', 'low margin') or thrust < bound:
            return out
        if math.isinf(found):
            past = (
                f'Thrust {_kilonewtons(thrust)} is beyond {_kilonewtons(searched)}, up to '
                f'which the worst case over the uncertain parameters was searched'
            )
        else:
            how = 'instability' if worst.result.mode is None else worst.result.mode.value
            where = (
                'inside the uncertain ranges'
                if worst.result.limit is None
                else f'as {worst.result.limit}'
            )
            past = (
                f'Thrust {_kilonewtons(thrust)} is at or past the worst-case critical '
                f'thrust {_kilonewtons(found)} ({how} {where})'
            )
        return replace(
            out,
            level=Level.WARN,
            situation='past worst case',
            message=(
                f'{past}: stable only if the uncertain parameters are as given. {out.message}'
            ),
        )

    def _with_identification(self, out: Outputs, status: IdentificationStatus) -> Outputs:
        """``out`` with the identification's row: its situation, a warning's level and
        message, and the identified critical thrust and margin where one is in use."""
        out = replace(out, identification=status.situation)
        if status.level > out.level:
            out = replace(out, level=status.level)
        if status.level is not Level.OK:
            out = replace(out, message=f'{out.message} {status.message}')
        used = status.used
        if used is None or math.isnan(out.critical_thrust):
            return out
        critical = used.critical_thrust
        margin = (
            math.nan
            if math.isnan(out.margin)
            else stability_margin(self.thrust, critical, self.shown.searched_thrust)
        )
        return replace(out, critical_thrust_identified=critical, margin_identified=margin)

    def worst_case_shown(self, now: float) -> tuple[VehicleWorstCase | None, str]:
        """The worst case the outputs show at ``now`` and over what, in words."""
        out = self._nominal_outputs(now)
        status = self.identification_status(now)
        worst, _ = self._worst_shown(out, status)
        if worst is None:
            return None, ''
        if worst is self.worst_case:
            return worst, 'the uncertainty.* ranges'
        return worst, 'the identified damping intervals and the other uncertainty.* ranges'

    def _worst_shown(
        self, out: Outputs, status: IdentificationStatus
    ) -> tuple[VehicleWorstCase | None, float]:
        """The worst case the outputs show and the critical thrust that caps it: over the
        ``uncertainty.*`` box and capped by the configuration's own critical thrust; while an
        identification is in use, over its box and capped by the identified critical thrust.
        Until that box's worst case is known, the newest known worst case over a box that
        holds it stands in (a worst case over more is never above one over less); else none.
        """
        used = status.used if self.parameters['identification.use'] else None
        if used is None:
            return self.worst_case, out.critical_thrust
        if math.isnan(out.critical_thrust):
            return None, math.nan
        known = []
        if self.identified_worst is not None:
            serial, box, worst = self.identified_worst
            if isinstance(worst, VehicleWorstCase):
                if serial == used.serial and box == used.ranges:
                    return worst, used.critical_thrust
                known.append((box, worst))
        if self.worst_case is not None:
            known.append((self.ranges, self.worst_case))
        for box, worst in known:
            if _holds(box, worst.vehicle, used.ranges, used.updated):
                return worst, used.critical_thrust
        return None, math.nan

    def _nominal_outputs(self, now: float) -> Outputs:
        """The outputs of the configuration as given, without its worst case."""
        nan = math.nan
        if self.vehicle is None:
            return Outputs(
                nan, UNKNOWN, nan, Level.ERROR, f'No valid model: {self.problem}.', 'no model'
            )
        if self.rebuild_failure is not None:
            return Outputs(
                nan,
                UNKNOWN,
                nan,
                Level.ERROR,
                f'No valid model: {_sentence(self.rebuild_failure.reason)}; the '
                f'outputs stay unknown until a configuration builds.',
                'no model',
            )
        a = self.shown
        if a is None:
            fault = self.faults.get('rebuild')
            if fault is not None:
                return Outputs(
                    nan,
                    UNKNOWN,
                    nan,
                    Level.WARN,
                    f'No model yet: {_sentence(fault.describe(self.rebuild_running, now))}.',
                    'worker retry',
                )
            return Outputs(
                nan,
                UNKNOWN,
                nan,
                Level.WARN,
                'Rebuilding the model for the new configuration.',
                'rebuilding',
            )
        critical = a.critical_thrust
        if self.thrust is None:
            return Outputs(
                nan, UNKNOWN, critical, Level.STALE, 'No thrust received yet.', 'no thrust'
            )
        if not self.fresh(now):
            timeout = self.parameters['monitor.stale_timeout']
            return Outputs(
                nan,
                UNKNOWN,
                critical,
                Level.STALE,
                f'No thrust for {self.thrust_age(now):.1f} s (timeout {timeout:g} s).',
                'stale',
            )
        thrust = self.thrust
        margin = a.margin(thrust)
        at = _kilonewtons(thrust)
        first = (
            'no instability found up to ' + _kilonewtons(a.searched_thrust)
            if math.isinf(critical)
            else f'the first critical thrust is {_kilonewtons(critical)} ({a.mode.value})'
        )
        past = thrust >= critical
        if not a.covers(thrust):
            level = Level.ERROR if past else Level.WARN
            search = self._search_status(now)
            if isinstance(search, Fault):
                return Outputs(
                    margin,
                    UNKNOWN,
                    critical,
                    level,
                    f'Thrust {at} is beyond the searched range, and the search up to it '
                    f'waits: {search.describe(False, now)} ({first}).',
                    'worker retry',
                )
            if self.extension() is not None:
                return Outputs(
                    margin,
                    UNKNOWN,
                    critical,
                    level,
                    f'Thrust {at} is beyond the searched range; searching up to it ({first}).',
                    'beyond range',
                )
            searched = f'p_max {a.result.p_max:g} = {_kilonewtons(a.searched_thrust)}'
            why = (
                'the search failed'
                if isinstance(self.results.get(WINDOWS.kind), Failure)
                else f'the search stops at p_max {SEARCH_CAP:g}'
            )
            return Outputs(
                margin,
                UNKNOWN,
                critical,
                level,
                f'Thrust {at} is beyond the searched range ({searched}) and {why}; {first}.',
                'beyond cap',
            )
        state = self._state_at(a, thrust)
        if isinstance(state, Failure):
            return Outputs(
                margin,
                UNKNOWN,
                critical,
                Level.ERROR,
                f'{_sentence(state.reason)} (thrust {at}); {first}.',
                'engine failure',
            )
        if state is None:
            search = self._search_status(now)
            if isinstance(search, Failure):
                return Outputs(
                    margin,
                    UNKNOWN,
                    critical,
                    Level.ERROR,
                    f'Thrust {at} is past the first critical thrust and the windows beyond '
                    f'it are not known: {search.reason} ({first}).',
                    'engine failure',
                )
            if isinstance(search, Fault):
                return Outputs(
                    margin,
                    UNKNOWN,
                    critical,
                    Level.ERROR,
                    f'Thrust {at} is past the first critical thrust; the search of the '
                    f'windows beyond it waits: {search.describe(False, now)} ({first}).',
                    'worker retry',
                )
            being = 'are being searched' if search else 'are to be searched'
            return Outputs(
                margin,
                UNKNOWN,
                critical,
                Level.ERROR,
                f'Thrust {at} is past the first critical thrust; the windows beyond '
                f'it {being} ({first}).',
                'unstable',
            )
        if state is not State.STABLE:
            return Outputs(
                margin,
                state.value,
                critical,
                Level.ERROR,
                f'{state.value.capitalize()} at thrust {at}; {first}.',
                'unstable',
            )
        if past:
            return Outputs(
                margin,
                state.value,
                critical,
                Level.ERROR,
                f'Thrust {at} is past the first critical thrust, in a window that '
                f'restabilises; {first}.',
                'restabilised',
            )
        warn_margin = self.parameters['monitor.warn_margin']
        if margin < warn_margin:
            return Outputs(
                margin,
                state.value,
                critical,
                Level.WARN,
                f'Stability margin {margin:.2f} is below {warn_margin:g}: thrust {at}, {first}.',
                'low margin',
            )
        return Outputs(
            margin,
            state.value,
            critical,
            Level.OK,
            f'Stable with margin {margin:.2f}: thrust {at}, {first}.',
            'stable',
        )

    def _search_status(self, now: float) -> bool | Fault | Failure:
        """Where the window search stands: running (True), waiting for a retry after its
        engine process died (its Fault), failed (its Failure), or not out (False)."""
        kind = WINDOWS.kind
        if kind in self.running:
            return True
        if self._waiting(kind, now):
            return self.faults[kind]
        known = self.results.get(kind)
        return known if isinstance(known, Failure) else False

    def _state_at(self, a: Assessment, thrust: float) -> State | Failure | None:
        """The state at ``thrust``; None where only the deferred windows can tell. From the
        first critical thrust on, stable only strictly inside a window that restabilises:
        at Tc itself the spectrum is on the boundary, and the first instability holds."""
        state = self._spectrum_state(a, thrust)
        if state is not State.STABLE or not thrust >= a.critical_thrust:
            return state
        if a.complete:
            inside = any(w.state is State.STABLE and w.start < thrust < w.end for w in a.windows)
        else:
            inside = thrust > a.critical_thrust
        return state if inside else a.mode

    def _spectrum_state(self, a: Assessment, thrust: float) -> State | Failure | None:
        if not (a.complete or thrust < a.critical_thrust) and a.model.modes is None:
            return None  # the full model's spectrum is too slow for the thread asking
        cache = self._state_cache
        if cache is None or cache[0] is not a or cache[1] != thrust:
            try:
                state: State | Failure = a.state_at(thrust)
            except Exception as error:  # noqa: B902 - e.g. LinAlgError on an extreme model
                state = self.failed(Failure.of('the state at the latest thrust', error))
            cache = self._state_cache = (a, thrust, state)
        return cache[2]

    def state_change(self, outputs: Outputs) -> tuple[Level, str] | None:
        """The log line (level, text) for a change of the published state, once per change:
        INFO (OK) back to stable, ERROR into flutter or divergence, WARN to unknown."""
        before, after = self.published_state, outputs.state
        self.published_state = after
        if before == after or before is None and after == UNKNOWN:
            return None
        level = {'stable': Level.OK, UNKNOWN: Level.WARN}.get(after, Level.ERROR)
        return (
            level,
            f'{self.name}: stability state {before or "none"} -> {after}: {outputs.message}',
        )
