"""Virtual loads evaluated in Python every tick, beside the compiled step: an FMU through fmpy.

The worker calls :meth:`ExternalLoad.evaluate` between the compiled halves of the tick (after the
observer, :func:`loadsim.runtime.tick.observe`) and prediction's loop does the same
(:func:`loadsim.analysis.predict.run_loop` with ``external``), so the one-loop equality holds;
the force then enters the tick as a compiled model's does (kind EXTERNAL of
:mod:`loadsim.controller.virtual_load`: the ``virtual_load_n`` channel, the clamp at
``max_force_n``). A failure (an exception, a non-finite force) raises :class:`LoadFault`, which
the worker turns into a trip and a controlled unload in that tick.

A stream (:class:`loadsim.profiles.StreamLoad`) is read from its UDP socket (:class:`Stream`,
the frame :data:`FRAME`); prediction replays the values a run received (:class:`Replayed`,
from the run's ``virtual_load_input`` channel).

An FMU (:class:`loadsim.profiles.FmuLoad`) is checked when it is loaded: a missing file, a
variable missing or not a real of the right causality, no co-simulation interface, or a step
cost whose p99 over :data:`COST_STEPS` steps exceeds :data:`COST_BUDGET_FRACTION` of the period
raise :class:`LoadRefused` naming the field under ``virtual_load`` (the cost as CPU time: the
thread's preemption on a loaded machine is the host's, not the FMU's).
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import shutil
import socket
import struct
import tempfile
import time
from pathlib import Path

import numpy as np

from loadsim.errors import ConfigError
from loadsim.profiles import COMPILED_MODELS, FmuLoad, StreamLoad, VirtualLoad, fmu_path

__all__ = [
    "COST_BUDGET_FRACTION",
    "COST_STEPS",
    "FRAME",
    "FRAME_MAGIC",
    "ExternalLoad",
    "Fmu",
    "LoadFault",
    "LoadRefused",
    "Replayed",
    "Stream",
    "fmu_file",
    "open_external",
]

#: Steps timed at load time, and the share of the period their p99 may take.
COST_STEPS = 2000
COST_BUDGET_FRACTION = 0.30
_REAL_TYPES = ("Real", "Float64")  # FMI 2.0, FMI 3.0
_INPUTS = ("position_mm", "velocity_mm_s", "acceleration_mm_s2", "time_s")
_OFFERED_NAMES = 20  # variable names a refusal offers at most
#: A stream's frame, little-endian, 20 bytes: magic, sequence number (uint32, increasing by one
#: per frame), the sender's timestamp in s (float64), the value (float32: the force in N or the
#: flight condition; float32 as the record keeps it, so that a replay is exact).
FRAME = struct.Struct("<4sIdf")
FRAME_MAGIC = b"LSVL"


class LoadFault(ConfigError):
    """A virtual load failed while it ran: an exception, or a force that is not finite."""


class LoadRefused(ConfigError):
    """A virtual load that cannot be used, at ``field`` (keys under the profile's ``virtual_load``)."""

    def __init__(self, field: tuple[str, ...], message: str):
        super().__init__(f"virtual_load.{'.'.join(field)}: {message}")
        self.field, self.reason = field, message


class ExternalLoad:
    """A load evaluated in Python: :meth:`force_n` takes the tick's measured test-article
    position and its speed and acceleration estimates (as the compiled models do) and the run
    time, and gives the model the motion toward the load actuator from the first call's
    position (the convention of :mod:`loadsim.profiles.virtual_load`)."""

    name = "external load"

    def __init__(self) -> None:
        self._start_mm = math.nan

    def evaluate(self, test_position_mm: float, test_speed_mm_s: float, test_accel_mm_s2: float, t_s: float) -> float:
        """The tick's input to the compiled step: the model's force in N (unclamped), or for a
        stream of a flight condition that condition; :class:`LoadFault` when it fails."""
        if math.isnan(self._start_mm):
            self._start_mm = test_position_mm
        try:
            value = self._evaluate(self._start_mm - test_position_mm, -test_speed_mm_s, -test_accel_mm_s2, t_s)
        except LoadFault:
            raise
        except Exception as exc:
            raise LoadFault(f"{self.name} failed at t = {t_s:.4f} s: {type(exc).__name__}: {exc}") from None
        if not math.isfinite(value):
            raise LoadFault(f"{self.name} returned {value} at t = {t_s:.4f} s")
        return value

    def _evaluate(self, x_mm: float, v_mm_s: float, a_mm_s2: float, t_s: float) -> float:
        raise NotImplementedError

    def close(self) -> None:
        """Release what the load holds (idempotent)."""

    def info(self) -> dict:
        """What the run record says about the load."""
        return {}


def fmu_file(load: FmuLoad) -> Path:
    """The FMU's file: ``load.path`` if absolute, else in the profile library; LoadRefused at
    ``path`` when it lies outside the directories FMUs may be loaded from (:func:`loadsim.profiles.fmu_path`)."""
    try:
        return fmu_path(load.path)
    except ValueError as exc:
        raise LoadRefused(("path",), str(exc)) from None


def _digest(path: Path) -> str:
    sha = hashlib.sha256()
    with path.open("rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            sha.update(block)
    return sha.hexdigest()


class Fmu(ExternalLoad):
    """An FMI 2.0 or 3.0 co-simulation FMU, instantiated once, its declared inputs set and one
    period stepped every tick (the values and references in ctypes arrays made once)."""

    def __init__(self, load: FmuLoad, period_s: float, measure: bool = True):
        super().__init__()
        import fmpy  # the FMU machinery loads only for an FMU

        path = fmu_file(load)
        if not path.is_file():
            raise LoadRefused(("path",), f"no FMU file at {path}")
        self.sha256 = _digest(path)
        if load.sha256 is not None and load.sha256 != self.sha256:
            raise LoadRefused(("sha256",), f"{path.name} has SHA-256 {self.sha256}, not the {load.sha256} the profile pins")
        try:
            md = fmpy.read_model_description(str(path))
        except Exception as exc:
            raise LoadRefused(("path",), f"{path.name} is not a readable FMU: {exc}") from None
        if md.coSimulation is None:
            raise LoadRefused(("path",), f"{path.name} has no co-simulation interface (FMI {md.fmiVersion})")
        if md.fmiVersion not in ("2.0", "3.0"):
            raise LoadRefused(("path",), f"{path.name} is FMI {md.fmiVersion}; FMI 2.0 or 3.0 is needed")
        self.name = f"FMU {md.modelName}"
        self.path, self.model_name, self.fmi_version, self.period_s = path, md.modelName, md.fmiVersion, period_s
        variables = {v.name: v for v in md.modelVariables}
        inputs = [(key, getattr(load.inputs, key)) for key in _INPUTS if getattr(load.inputs, key) is not None]
        self._slots = [_INPUTS.index(key) for key, _ in inputs]
        input_refs = [_real(variables, ("inputs", key), name, ("input",)) for key, name in inputs]
        output_ref = _real(variables, ("outputs", "force_n"), load.outputs.force_n, ("output",))
        parameters = {
            _real(variables, ("parameters", name), name, ("parameter", "input")): value for name, value in load.parameters.items()
        }
        self._unzipped = fmpy.extract(str(path), tempfile.mkdtemp(prefix="loadsim-fmu-"))
        self.step_cost_p99_s = None
        try:
            if measure:
                self.step_cost_p99_s = _step_cost_p99_s(md, self._unzipped, input_refs, output_ref, parameters, period_s)
                budget_s = COST_BUDGET_FRACTION * period_s
                if self.step_cost_p99_s > budget_s:
                    over = self.step_cost_p99_s / budget_s - 1
                    raise LoadRefused(
                        ("path",),
                        f"{path.name}'s step cost p99 {self.step_cost_p99_s * 1e6:.1f} us exceeds {COST_BUDGET_FRACTION:.0%} of the "
                        f"{period_s * 1e6:g} us period ({budget_s * 1e6:.1f} us) by {over:.0%}",
                    )
            self._step = _Stepper(md, self._unzipped, input_refs, output_ref, parameters, period_s)
        except BaseException:
            self.close()
            raise
        self._values = np.zeros(len(_INPUTS))

    def _evaluate(self, x_mm: float, v_mm_s: float, a_mm_s2: float, t_s: float) -> float:
        values = self._values
        values[0], values[1], values[2], values[3] = x_mm, v_mm_s, a_mm_s2, t_s
        return self._step(values, self._slots, t_s)

    def close(self) -> None:
        stepper = getattr(self, "_step", None)
        if stepper is not None:
            stepper.close()
            self._step = None
        if getattr(self, "_unzipped", None):
            shutil.rmtree(self._unzipped, ignore_errors=True)
            self._unzipped = None

    def info(self) -> dict:
        return {
            "model": "fmu",
            "fmu": self.model_name,
            "file": self.path.name,
            "sha256": self.sha256,
            "fmi_version": self.fmi_version,
            "step_cost_p99_s": self.step_cost_p99_s,
        }


def _real(variables: dict, field: tuple[str, ...], name: str, causalities: tuple[str, ...]) -> int:
    """The value reference of ``name``, a real of one of ``causalities``; else LoadRefused at ``field``."""
    variable = variables.get(name)
    if variable is None:
        raise LoadRefused(field, f"the FMU has no variable {name!r}{_offered(variables, causalities)}")
    if variable.type not in _REAL_TYPES:
        raise LoadRefused(field, f"the FMU's {name!r} is {variable.type}, not a real{_offered(variables, causalities)}")
    if variable.causality not in causalities:
        raise LoadRefused(
            field,
            f"the FMU's {name!r} has causality {variable.causality}, not {' or '.join(causalities)}{_offered(variables, causalities)}",
        )
    return variable.valueReference


def _offered(variables: dict, causalities: tuple[str, ...]) -> str:
    """The names a refused variable could have been: the FMU's reals of ``causalities`` (the first
    :data:`_OFFERED_NAMES`)."""
    names = [v.name for v in variables.values() if v.type in _REAL_TYPES and v.causality in causalities]
    kind = " or ".join(causalities)
    if not names:
        return f"; it has no real {kind} variable"
    more = f" and {len(names) - _OFFERED_NAMES} more" if len(names) > _OFFERED_NAMES else ""
    return f"; its real {kind} variables: {', '.join(names[:_OFFERED_NAMES])}{more}"


class _Stepper:
    """One FMU instance, initialised with the parameters; calling it sets the inputs, steps one
    period from ``t_s`` and returns the output."""

    def __init__(self, md, unzipped: str, input_refs: list[int], output_ref: int, parameters: dict[int, float], period_s: float):
        from fmpy import instantiate_fmu

        self._fmi3 = md.fmiVersion == "3.0"
        self._fmu = instantiate_fmu(unzipped, md, fmi_type="CoSimulation")
        self.period_s = period_s
        fmu = self._fmu
        count = len(input_refs)
        self._in_refs = (ctypes.c_uint32 * count)(*input_refs)
        self._in_values = (ctypes.c_double * count)()
        self._out_ref = (ctypes.c_uint32 * 1)(output_ref)
        self._out_value = (ctypes.c_double * 1)()
        refs, values = list(parameters), list(parameters.values())
        if self._fmi3:  # doStep's four results, made once
            self._event, self._terminate, self._early = ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool()
            self._reached_s = ctypes.c_double()
            self._step_results = tuple(ctypes.byref(v) for v in (self._event, self._terminate, self._early, self._reached_s))
            fmu.enterInitializationMode(startTime=0.0)
            if refs:
                fmu.setFloat64(refs, values)
        else:
            fmu.setupExperiment(startTime=0.0)
            if refs:
                fmu.setReal(refs, values)  # parameters before initialisation (FMI 2.0)
            fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        self._count = count

    def __call__(self, values: np.ndarray, slots: list[int], t_s: float) -> float:
        fmu, inputs, count = self._fmu, self._in_values, self._count
        for i in range(count):
            inputs[i] = values[slots[i]]
        if self._fmi3:
            fmu.fmi3SetFloat64(fmu.component, self._in_refs, count, inputs, count)
            fmu.fmi3DoStep(fmu.component, t_s, self.period_s, True, *self._step_results)
            if self._terminate.value or self._early.value:
                raise RuntimeError(f"the FMU ended its step early at {self._reached_s.value:.4f} s (terminate: {self._terminate.value})")
            fmu.fmi3GetFloat64(fmu.component, self._out_ref, 1, self._out_value, 1)
        else:
            fmu.fmi2SetReal(fmu.component, self._in_refs, count, inputs)
            fmu.fmi2DoStep(fmu.component, t_s, self.period_s, 1)
            fmu.fmi2GetReal(fmu.component, self._out_ref, 1, self._out_value)
        return self._out_value[0]

    def close(self) -> None:
        if self._fmu is None:
            return
        fmu, self._fmu = self._fmu, None
        try:
            fmu.terminate()
        except Exception:  # a faulted FMU may refuse to terminate; its instance is freed all the same
            pass
        fmu.freeInstance()


def _step_cost_p99_s(md, unzipped: str, input_refs, output_ref, parameters, period_s: float) -> float:
    """p99 of the time one tick's set, step and get takes, over COST_STEPS steps of a probe
    instance driven by a 1 mm, 5 Hz sine (its outputs not judged): the thread's CPU time, so
    that a loaded machine's preemption of the thread is not charged to the FMU."""
    stepper = _Stepper(md, unzipped, input_refs, output_ref, parameters, period_s)
    values = np.zeros(len(_INPUTS))
    slots = list(range(len(input_refs)))
    costs_s = np.empty(COST_STEPS)
    clock = time.thread_time_ns
    try:
        for k in range(COST_STEPS):
            t_s = k * period_s
            values[:] = math.sin(2 * math.pi * 5 * t_s)
            start_ns = clock()
            stepper(values, slots, t_s)
            costs_s[k] = (clock() - start_ns) * 1e-9
    except Exception as exc:
        raise LoadRefused(("path",), f"the FMU failed while its step cost was measured: {type(exc).__name__}: {exc}") from None
    finally:
        stepper.close()
    return float(np.percentile(costs_s, 99))


class Stream(ExternalLoad):
    """A stream's socket on 127.0.0.1:``port``, read without blocking once per tick: every
    datagram waiting is read (``recv_into`` one preallocated buffer) and the newest valid
    frame's value kept; a frame whose sequence number is not above the last one kept is dropped
    (a duplicate or out of order), a datagram that is not a frame too, and both are counted.
    Silent for ``stale_after_s`` of wall-clock time (or from the run's first tick), it raises
    :class:`LoadFault` ("stale"). The run's statistics: frames kept, dropped, malformed, lost
    (gaps in the sequence), late (kept more than 1.5 periods after the one before) and the
    longest gap between frames kept."""

    def __init__(self, load: StreamLoad, period_s: float):
        super().__init__()
        self.name = f"stream on UDP port {load.port}"
        self.port, self.stale_after_s, self.period_s = load.port, load.stale_after_s, period_s
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._socket.bind(("127.0.0.1", load.port))
        except OSError as exc:
            self._socket.close()
            raise LoadRefused(("port",), f"cannot listen on UDP port {load.port}: {exc.strerror or exc}") from None
        self._socket.setblocking(False)
        self._buffer = bytearray(FRAME.size + 1)  # one byte over: a longer datagram shows as too long
        self._sequence = -1
        self._value = 0.0  # until the first frame: no force (a condition table at its lowest row)
        self._opened_s = math.nan  # the first tick's time: staleness and gaps in wall-clock time, the sender's
        self._received_s = math.nan  # when the last frame kept arrived
        self.frames = self.dropped = self.malformed = self.lost = self.late = 0
        self.max_gap_s = 0.0

    def _evaluate(self, x_mm: float, v_mm_s: float, a_mm_s2: float, t_s: float) -> float:
        receive, buffer, unpack = self._socket.recv_into, self._buffer, FRAME.unpack_from
        now_s = time.monotonic()
        if math.isnan(self._opened_s):
            self._opened_s = now_s
        while True:
            try:
                size = receive(buffer)
            except BlockingIOError:
                break
            if size != FRAME.size:
                self.malformed += 1
                continue
            magic, sequence, _sent_s, value = unpack(buffer)
            if magic != FRAME_MAGIC or not math.isfinite(value):
                self.malformed += 1
                continue
            if sequence <= self._sequence:
                self.dropped += 1
                continue
            if self._sequence >= 0:
                self.lost += sequence - self._sequence - 1
            self._sequence, self._value = sequence, value
            self.frames += 1
            self._kept(now_s)
        last_s = self._opened_s if math.isnan(self._received_s) else self._received_s
        if now_s - last_s >= self.stale_after_s:
            since = "since the run's first tick" if math.isnan(self._received_s) else f"after frame {self._sequence}"
            raise LoadFault(
                f"{self.name} is stale: no frame for {now_s - last_s:.3f} s ({since}; stale after {self.stale_after_s:g} s) "
                f"at t = {t_s:.4f} s"
            )
        return self._value

    def _kept(self, now_s: float) -> None:
        """Count the gap since the frame kept before (late: over 1.5 periods)."""
        if not math.isnan(self._received_s):
            gap_s = now_s - self._received_s
            self.max_gap_s = max(self.max_gap_s, gap_s)
            self.late += gap_s > 1.5 * self.period_s
        self._received_s = now_s

    def close(self) -> None:
        self._socket.close()

    def info(self) -> dict:
        return {
            "model": "stream",
            "port": self.port,
            "frames": self.frames,
            "dropped": self.dropped,
            "malformed": self.malformed,
            "lost": self.lost,
            "late": self.late,
            "max_gap_s": self.max_gap_s,
        }


class Replayed(ExternalLoad):
    """The values a run's load received, one per tick (its ``virtual_load_input`` channel over
    the profile's samples), given back in order: a stream's run replayed by prediction."""

    name = "replayed stream"

    def __init__(self, values: np.ndarray):
        super().__init__()
        self._values = np.asarray(values, dtype=np.float64)
        self._next = 0

    def _evaluate(self, x_mm: float, v_mm_s: float, a_mm_s2: float, t_s: float) -> float:
        value = self._values[self._next]
        self._next += 1
        return float(value)


def open_external(load: VirtualLoad | None, period_s: float, measure: bool = True, predicting: bool = False) -> ExternalLoad | None:
    """The evaluator of a load that is not compiled (None for no load or a compiled one);
    ``measure``: time an FMU's step cost and refuse one over budget (at check and run start);
    ``predicting``: for a prediction, which a stream cannot have before it runs (refused)."""
    if load is None or load.model in COMPILED_MODELS:
        return None
    if isinstance(load, FmuLoad):
        return Fmu(load, period_s, measure)
    if isinstance(load, StreamLoad) and predicting:
        raise LoadRefused(("model",), "a streamed load is not known before it runs: a prediction replays a run's received values")
    if isinstance(load, StreamLoad):
        return Stream(load, period_s)
    raise TypeError(f"no evaluator for the virtual load {load.model!r}")
