"""SMT-BD1 serial link: the prompt-paced command scheduler and the pyserial link.

:class:`CommandScheduler` is the sending rule of the thesis's driver (``serial_cstm``,
appendix A) as pure logic in caller-supplied time; it drives the live :class:`SerialLink`
and the batch simulator alike. docs/amplifier.md states its rules.
"""

from __future__ import annotations

import contextlib
import errno
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import serial

from .protocol import (
    BAUD_RATE,
    PROMPT,
    SERIAL_SPEED_CONTROL,
    SHUTDOWN_SEQUENCE,
    STOP_SEQUENCE,
    XOFF,
    XON,
    check_speed_word,
    sequence_frames,
    speed_frame,
)

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable, Sequence
    from types import TracebackType

_PROMPT = PROMPT[0]
_IGNORED = frozenset((XON[0], XOFF[0]))
_REPLY_BYTES = frozenset(range(0x20, 0x7F)) | {0x0D, 0x0A}
_REJECTED = ord('?')


class LinkFault(StrEnum):
    """Why a link stopped working."""

    NO_PROMPT = 'no_prompt'
    """No ``:`` after a frame within the timeout, retries included."""

    DISCONNECT = 'disconnect'
    """The port failed (unplugged, closed pty, I/O error)."""

    GARBAGE = 'garbage'
    """Bytes that are neither prompt nor reply text arrived."""


class SchedulerState(StrEnum):
    """Life cycle of a :class:`CommandScheduler`."""

    RUNNING = 'running'
    STOPPING = 'stopping'
    """Sending the stop frames after a fault or :meth:`CommandScheduler.stop`."""

    STOPPED = 'stopped'
    """Nothing more will be sent."""


_RUNNING = SchedulerState.RUNNING
"""A module name for the member: an enum class attribute costs 70 ns a lookup (1 kHz path)."""


@dataclass(frozen=True)
class SchedulerConfig:
    """Timing of a :class:`CommandScheduler` (seconds)."""

    prompt_timeout: float = 0.1
    """Wait for ``:`` after a frame is written; a 7-byte frame and prompt take 8.3 ms."""

    max_retries: int = 2
    """Resends of a frame without prompt before the link faults."""

    watchdog_time: float | None = 0.020
    """Demand age after which 0 rpm is sent; None disables the watchdog."""

    latency_window: int = 10000
    """Number of most recent command-to-wire latencies kept for the statistics."""

    def __post_init__(self) -> None:
        if not self.prompt_timeout > 0:
            raise ValueError(f'prompt_timeout must be positive, got {self.prompt_timeout!r}')
        if self.max_retries < 0:
            raise ValueError(f'max_retries must be >= 0, got {self.max_retries!r}')
        if self.watchdog_time is not None and not self.watchdog_time > 0:
            raise ValueError(
                f'watchdog_time must be positive or None, got {self.watchdog_time!r}'
            )
        if self.latency_window < 1:
            raise ValueError(f'latency_window must be >= 1, got {self.latency_window!r}')


@dataclass(frozen=True)
class LinkStats:
    """Counters and figures of a link (times in seconds)."""

    frames: int
    """All frames written, resends included."""
    speed_frames: int
    """``CV`` frames written for demands, resends excluded."""
    command_frames: int
    """Command-file and stop frames written, resends excluded."""
    prompts: int
    """Prompts that completed a frame in flight."""
    stray_prompts: int
    """Prompts with no frame in flight (late answers to a resent frame)."""
    timeouts: int
    """Frames that got no prompt within ``prompt_timeout``."""
    errors: int
    """Replies containing ``?`` (command rejected)."""
    garbage_bytes: int
    """Received bytes that are neither prompt nor reply text."""
    superseded: int
    """Demands replaced by a newer one before they were sent."""
    watchdog_trips: int
    """Times the watchdog replaced a stale demand by 0 rpm."""
    command_rate_hz: float
    """Speed frames per second between the first and the last one (0 if < 2)."""
    latency_p50: float
    """Median time from a demand's offer to the writing of its frame (NaN if none)."""
    latency_p99: float
    """99th percentile of that latency (NaN if none)."""
    latencies: tuple[float, ...] = field(repr=False)
    """The most recent latencies (``SchedulerConfig.latency_window``)."""


@dataclass
class _InFlight:
    frame: bytes
    is_speed: bool
    sent_at: float
    attempts: int


class CommandScheduler:
    """One-frame-in-flight, newest-demand-wins scheduler for the ``:`` prompt protocol.

    Call :meth:`offer` with demands, :meth:`on_bytes` with received bytes and
    :meth:`poll` whenever time passes; write what :meth:`poll` returns at once
    (its time is taken as the write time). Times must not decrease. The stop of a fault
    (no prompt, garbage, a failed port) sends its frames at once, unpaced, without waiting
    for the prompt of the frame in flight: a device that does not answer, or answers
    garbage, may never prompt, and the motor is to be at 0 rpm within milliseconds of the
    fault. So does a requested stop once one of its frames got no prompt: waiting for
    each would make a stop of n frames take n prompt timeouts instead of at most one.
    """

    def __init__(
        self,
        config: SchedulerConfig | None = None,
        stop_frames: Sequence[bytes] = (speed_frame(0),),
    ) -> None:
        self.config = config or SchedulerConfig()
        self._prompt_timeout = self.config.prompt_timeout
        self._watchdog_time = self.config.watchdog_time
        self._stop_frames = tuple(stop_frames)
        self._state = SchedulerState.RUNNING
        self._fault: LinkFault | None = None
        self._commands: deque[bytes] = deque()
        self._in_flight: _InFlight | None = None
        self._demand: int | None = None
        self._demand_time = 0.0
        self._demand_fresh = False
        self._rejected = False
        self._stop_acknowledged = False
        self._unpaced = False
        self._urgent = False
        self._owed_prompts = 0
        self._sent_word = 0
        self._latencies: deque[float] = deque(maxlen=self.config.latency_window)
        self._first_speed_time: float | None = None
        self._last_speed_time: float | None = None
        self._counts = dict.fromkeys(
            (
                'frames',
                'speed_frames',
                'command_frames',
                'prompts',
                'stray_prompts',
                'timeouts',
                'errors',
                'garbage_bytes',
                'superseded',
                'watchdog_trips',
            ),
            0,
        )

    @property
    def state(self) -> SchedulerState:
        """Life-cycle state."""
        return self._state

    @property
    def fault(self) -> LinkFault | None:
        """The fault that stopped the link, or None."""
        return self._fault

    @property
    def stop_acknowledged(self) -> bool:
        """Every stop frame got its prompt (False until the stop has ended so)."""
        return self._stop_acknowledged

    @property
    def watchdog_trips(self) -> int:
        """Times the watchdog replaced a stale demand by 0 rpm."""
        return self._counts['watchdog_trips']

    @property
    def in_flight(self) -> bytes | None:
        """The frame waiting for its prompt, or None."""
        return None if self._in_flight is None else self._in_flight.frame

    @property
    def commands_pending(self) -> int:
        """Queued command frames not yet sent."""
        return len(self._commands)

    @property
    def idle(self) -> bool:
        """True when no frame is in flight and no command is queued."""
        return self._in_flight is None and not self._commands

    def queue_commands(self, frames: Iterable[bytes]) -> None:
        """Queue command frames; they are sent in order, each after the previous prompt.

        Queued commands go before any demand.
        """
        if self._state is not SchedulerState.RUNNING:
            raise RuntimeError(f'cannot queue commands in state {self._state}')
        self._commands.extend(frames)

    def offer(self, word: int, t: float) -> None:
        """Make ``word`` the newest demand, offered at time ``t``.

        Ignored unless the scheduler is running.
        """
        check_speed_word(word)
        if self._state is not _RUNNING:
            return
        if self._demand_fresh:
            self._counts['superseded'] += 1
        self._demand = word
        self._demand_time = t
        self._demand_fresh = True

    def offer_stop(self, t: float) -> None:
        """Make 0 rpm the newest demand, offered at ``t``, and send it at once (a safety stop).

        With a non-zero word on the wire it goes out behind the frame in flight, not after
        that frame's prompt; the prompt it overtook is still owed, so the pacing of the
        frames after it holds. Ignored unless the scheduler is running.
        """
        self.offer(0, t)
        if self._state is _RUNNING and self._in_flight is not None and self._sent_word != 0:
            self._urgent = True

    def on_bytes(self, data: bytes, t: float) -> None:
        """Take received bytes; a prompt completes the frame in flight."""
        for byte in data:
            if byte == _PROMPT:
                if self._owed_prompts:  # the prompt of a frame a safety stop overtook
                    self._owed_prompts -= 1
                    self._counts['prompts'] += 1
                    continue
                if self._in_flight is None:
                    self._counts['stray_prompts'] += 1
                    continue
                self._counts['prompts'] += 1
                if self._rejected:
                    self._counts['errors'] += 1
                self._rejected = False
                self._in_flight = None
            elif byte in _REPLY_BYTES:
                if byte == _REJECTED:
                    self._rejected = True
            elif byte not in _IGNORED:
                self._counts['garbage_bytes'] += 1
                if self._state is SchedulerState.RUNNING:
                    self._begin_stop(self._stop_frames, LinkFault.GARBAGE)

    def fail(self, fault: LinkFault) -> None:
        """Record a fault found outside the scheduler and start the stop frames."""
        if self._state is SchedulerState.RUNNING:
            self._begin_stop(self._stop_frames, fault)

    def stop(self, frames: Sequence[bytes]) -> None:
        """Send ``frames`` (each once, after the frame in flight) and then nothing more."""
        if self._state is SchedulerState.RUNNING:
            self._begin_stop(tuple(frames), None)

    def abort(self) -> None:
        """Give up at once: nothing more is sent (the port is gone)."""
        self._commands.clear()
        self._in_flight = None
        self._state = SchedulerState.STOPPED

    def next_deadline(self) -> float | None:
        """Earliest time at which :meth:`poll` may act without new input, or None."""
        deadlines = []
        if self._in_flight is not None:
            deadlines.append(self._in_flight.sent_at + self._prompt_timeout)
        if self._watchdog_armed():
            deadlines.append(self._demand_time + self._watchdog_time)
        return min(deadlines, default=None)

    def poll(self, t: float) -> bytes | None:
        """Return the frame to write at time ``t``, or None."""
        watchdog = self._watchdog_time
        if (watchdog is not None and t - self._demand_time >= watchdog
                and self._watchdog_armed()):
            self._counts['watchdog_trips'] += 1
            self._demand = 0
            self._demand_time += watchdog
            self._demand_fresh = True
        flight = self._in_flight
        if self._urgent:
            self._urgent = False
            if flight is not None and self._state is _RUNNING and self._demand_fresh:
                self._owed_prompts += 1
                return self._send_demand(t, 1)
        if flight is not None:
            if t - flight.sent_at < self._prompt_timeout:
                return None
            self._counts['timeouts'] += 1
            self._rejected = False
            self._in_flight = None
            self._owed_prompts = 0
            if self._state is SchedulerState.STOPPING:
                self._unpaced = True
            elif self._state is SchedulerState.RUNNING:
                if flight.attempts > self.config.max_retries:
                    self._begin_stop(self._stop_frames, LinkFault.NO_PROMPT)
                elif flight.is_speed:
                    return self._send_demand(t, flight.attempts + 1)
                else:
                    return self._send(flight.frame, t, False, flight.attempts + 1)
        if self._state is SchedulerState.STOPPED:
            return None
        if self._commands:
            self._counts['command_frames'] += 1
            if self._unpaced:
                self._counts['frames'] += 1
                return self._commands.popleft()
            return self._send(self._commands.popleft(), t, False, 1)
        if self._state is SchedulerState.STOPPING:
            self._state = SchedulerState.STOPPED
            self._stop_acknowledged = not self._unpaced
            return None
        if self._demand_fresh:
            return self._send_demand(t, 1)
        return None

    def stats(self) -> LinkStats:
        """Return a snapshot of the counters and figures."""
        rate = 0.0
        speed_frames = self._counts['speed_frames']
        if speed_frames > 1 and self._last_speed_time > self._first_speed_time:
            rate = (speed_frames - 1) / (self._last_speed_time - self._first_speed_time)
        latencies = tuple(self._latencies)
        if latencies:
            p50, p99 = (float(v) for v in np.percentile(latencies, [50.0, 99.0]))
        else:
            p50 = p99 = float('nan')
        return LinkStats(
            **self._counts,
            command_rate_hz=rate,
            latency_p50=p50,
            latency_p99=p99,
            latencies=latencies,
        )

    def _watchdog_armed(self) -> bool:
        return (
            self._watchdog_time is not None
            and self._state is _RUNNING
            and self._demand not in (None, 0)
        )

    def _send_demand(self, t: float, attempts: int) -> bytes:
        # A fresh demand is counted and timed; a resend of the same demand is not.
        if self._demand_fresh:
            self._demand_fresh = False
            self._counts['speed_frames'] += 1
            self._latencies.append(t - self._demand_time)
            if self._first_speed_time is None:
                self._first_speed_time = t
            self._last_speed_time = t
        self._sent_word = self._demand
        return self._send(speed_frame(self._demand), t, True, attempts)

    def _send(self, frame: bytes, t: float, is_speed: bool, attempts: int) -> bytes:
        self._in_flight = _InFlight(frame, is_speed, t, attempts)
        self._counts['frames'] += 1
        return frame

    def _begin_stop(self, frames: Sequence[bytes], fault: LinkFault | None) -> None:
        self._fault = fault
        self._state = SchedulerState.STOPPING
        self._commands = deque(frames)
        self._demand_fresh = False
        if fault is not None:  # the frame in flight is owed nothing: stop at once
            self._in_flight = None
            self._rejected = False
            self._unpaced = True


class LinkError(Exception):
    """Base of the serial link's errors."""


class PortError(LinkError):
    """The serial port cannot be opened."""

    def __init__(self, port: str, message: str) -> None:
        super().__init__(message)
        self.port = port


class PortMissingError(PortError):
    """The serial port does not exist."""


class PortBusyError(PortError):
    """Another process holds the serial port (exclusive lock)."""


class LinkFaultError(LinkError):
    """The link faulted; it sent its stop frames and accepts no more demands."""

    def __init__(self, fault: LinkFault) -> None:
        super().__init__(f'SMT-BD1 link fault: {fault}')
        self.fault = fault


_MISSING_ERRNOS = frozenset((errno.ENOENT, errno.ENODEV, errno.ENXIO))
_BUSY_ERRNOS = frozenset((errno.EAGAIN, errno.EWOULDBLOCK, errno.EBUSY))
_READ_TIMEOUT = 0.05
_WRITE_TIMEOUT = 1.0


@dataclass(frozen=True)
class LinkConfig:
    """Settings of a :class:`SerialLink`."""

    port: str
    """Serial device, e.g. ``/dev/ttyS0`` or a pty's slave path."""

    baudrate: int = BAUD_RATE
    scheduler: SchedulerConfig = field(default_factory=SchedulerConfig)
    init_sequence: tuple[str, ...] = SERIAL_SPEED_CONTROL
    """Command files sent by :meth:`SerialLink.open`, in order."""

    disconnect_at_close: bool = False
    """Send ``disconnect.txt`` after the stop sequence in :meth:`SerialLink.close`."""

    command_directory: Path | None = None
    """Where the command files are; None searches the package's ``config/``."""

    def __post_init__(self) -> None:
        if not self.port:
            raise ValueError('port must name a serial device, got an empty string')
        if self.baudrate <= 0:
            raise ValueError(f'baudrate must be positive, got {self.baudrate!r}')


class SerialLink:
    """Live SMT-BD1 link: pyserial port, a writer and a reader thread, one scheduler.

    :meth:`open` sends the init files, waiting for ``:`` after each command;
    :meth:`set_demand` offers speed words; :meth:`close` sends ``CV0000`` and
    ``stop.txt`` (and ``disconnect.txt`` on request) before closing the port, as
    ``mdlTerminate`` sends 0 rpm. ``on_fault`` is called once, from a link
    thread, when the link faults; it must not block.
    """

    def __init__(
        self,
        config: LinkConfig,
        on_fault: Callable[[LinkFault], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config
        self._on_fault = on_fault
        self._clock = clock
        directory = config.command_directory
        self._init_frames = sequence_frames(config.init_sequence, directory)
        self._stop_frames = [speed_frame(0), *sequence_frames(STOP_SEQUENCE, directory)]
        self._close_frames = list(self._stop_frames)
        if config.disconnect_at_close:
            self._close_frames += sequence_frames(SHUTDOWN_SEQUENCE, directory)
        self._cond = threading.Condition()
        self._port: serial.Serial | None = None
        self._scheduler: CommandScheduler | None = None
        self._threads: list[threading.Thread] = []
        self._halt = False
        self._fault_reported = False

    @property
    def is_open(self) -> bool:
        """True between a successful :meth:`open` and :meth:`close`."""
        return self._port is not None

    @property
    def fault(self) -> LinkFault | None:
        """The link's fault, or None."""
        with self._cond:
            return None if self._scheduler is None else self._scheduler.fault

    @property
    def watchdog_trips(self) -> int:
        """Times the watchdog replaced a stale demand by 0 rpm (a cheap read, no lock)."""
        return 0 if self._scheduler is None else self._scheduler.watchdog_trips

    def stats(self) -> LinkStats:
        """Return the scheduler's statistics."""
        with self._cond:
            if self._scheduler is None:
                raise RuntimeError('link was never opened')
            return self._scheduler.stats()

    def open(self) -> None:
        """Open the port, start the threads and send the init sequence.

        Raises :class:`PortMissingError`, :class:`PortBusyError` or
        :class:`PortError` when the port cannot be opened, and
        :class:`LinkFaultError` when the amplifier fails during the init sequence.
        """
        if self._port is not None:
            raise RuntimeError(f'link on {self.config.port} is already open')
        self._port = self._open_port()
        self._port.reset_input_buffer()
        self._scheduler = CommandScheduler(self.config.scheduler, self._stop_frames)
        self._scheduler.queue_commands(self._init_frames)
        self._halt = False
        self._fault_reported = False
        self._threads = [
            threading.Thread(target=self._write_loop, name='smtbd1-writer', daemon=True),
            threading.Thread(target=self._read_loop, name='smtbd1-reader', daemon=True),
        ]
        for thread in self._threads:
            thread.start()
        scheduler = self._scheduler
        with self._cond:
            self._cond.wait_for(
                lambda: scheduler.idle or scheduler.state is not SchedulerState.RUNNING,
                timeout=self._bound(len(self._init_frames)),
            )
            fault = scheduler.fault
            running = scheduler.state is SchedulerState.RUNNING and scheduler.idle
        if not running:
            self.close()
            raise LinkFaultError(fault or LinkFault.NO_PROMPT)

    def set_demand(self, word: int, safety_stop: bool = False) -> None:
        """Offer a new speed word; it is sent at the next prompt unless superseded.

        ``safety_stop`` (``word`` 0) sends it at once: :meth:`CommandScheduler.offer_stop`.
        """
        with self._cond:
            scheduler = self._scheduler
            if scheduler is None or self._port is None:
                raise RuntimeError(f'link on {self.config.port} is not open')
            if scheduler.fault is not None:
                raise LinkFaultError(scheduler.fault)
            if scheduler.state is not SchedulerState.RUNNING:
                raise RuntimeError(f'link on {self.config.port} is closing')
            if safety_stop and word == 0:
                scheduler.offer_stop(self._clock())
                self._cond.notify_all()
                return
            scheduler.offer(word, self._clock())
            # While a frame waits for its prompt the writer has nothing to send: the reader
            # wakes it when the prompt comes. Not waking it for each of the ~10 demands per
            # frame saves a thread switch per command (1 kHz).
            if scheduler.in_flight is None:
                self._cond.notify_all()

    def close(self) -> bool:
        """Send ``CV0000`` and the stop sequence, stop the threads, close the port.

        Returns whether the device acknowledged every stop frame (False: it may still be
        running). After a frame without prompt the stop frames go out unpaced, so a
        stop waits at most about one prompt timeout. A link that was not open returns True.
        """
        port, scheduler = self._port, self._scheduler
        if port is None or scheduler is None:
            return True
        with self._cond:
            scheduler.stop(self._close_frames)
            self._cond.notify_all()
            self._cond.wait_for(
                lambda: scheduler.state is SchedulerState.STOPPED,
                timeout=self._bound(len(self._close_frames)),
            )
            acknowledged = scheduler.stop_acknowledged
            scheduler.abort()
            self._halt = True
            self._cond.notify_all()
        with contextlib.suppress(serial.SerialException, OSError):
            port.cancel_read()
        for thread in self._threads:
            if thread is not threading.current_thread():
                thread.join()
        with contextlib.suppress(serial.SerialException, OSError):
            port.close()
        self._port = None
        return acknowledged

    def __enter__(self) -> SerialLink:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    def _bound(self, frames: int) -> float:
        cfg = self.config.scheduler
        per_frame = (cfg.max_retries + 1) * cfg.prompt_timeout
        return (frames + len(self._stop_frames) + 1) * per_frame + 1.0

    def _open_port(self) -> serial.Serial:
        name = self.config.port
        try:
            return serial.Serial(
                port=name,
                baudrate=self.config.baudrate,
                bytesize=serial.EIGHTBITS,
                parity=serial.PARITY_NONE,
                stopbits=serial.STOPBITS_ONE,
                xonxoff=True,
                timeout=_READ_TIMEOUT,
                write_timeout=_WRITE_TIMEOUT,
                exclusive=True,
            )
        except serial.SerialException as exc:
            if exc.errno in _MISSING_ERRNOS:
                raise PortMissingError(name, f'serial port {name} does not exist') from exc
            if exc.errno in _BUSY_ERRNOS:
                raise PortBusyError(
                    name, f'serial port {name} is in use by another process'
                ) from exc
            raise PortError(name, f'cannot open serial port {name}: {exc}') from exc

    def _take_fault(self) -> LinkFault | None:
        fault = self._scheduler.fault
        if fault is None or self._fault_reported:
            return None
        self._fault_reported = True
        return fault

    def _report(self, fault: LinkFault | None) -> None:
        if fault is not None and self._on_fault is not None:
            self._on_fault(fault)

    def _write_loop(self) -> None:
        scheduler, port = self._scheduler, self._port
        while True:
            with self._cond:
                if self._halt:
                    return
                frame = scheduler.poll(self._clock())
                if frame is not None:
                    try:
                        port.write(frame)
                    except (serial.SerialException, OSError):
                        scheduler.fail(LinkFault.DISCONNECT)
                        scheduler.abort()
                self._cond.notify_all()
                fault = self._take_fault()
                if frame is None and fault is None:
                    deadline = scheduler.next_deadline()
                    timeout = None if deadline is None else max(0.0, deadline - self._clock())
                    self._cond.wait(timeout)
            self._report(fault)

    def _read_loop(self) -> None:
        scheduler, port = self._scheduler, self._port
        while True:
            with self._cond:
                if self._halt:
                    return
            try:
                data = port.read(max(1, port.in_waiting))
            except (serial.SerialException, OSError):
                with self._cond:
                    if not self._halt:
                        scheduler.fail(LinkFault.DISCONNECT)
                        self._cond.notify_all()
                    fault = self._take_fault()
                self._report(fault)
                return
            if data:
                with self._cond:
                    scheduler.on_bytes(data, self._clock())
                    self._cond.notify_all()
                    fault = self._take_fault()
                self._report(fault)
