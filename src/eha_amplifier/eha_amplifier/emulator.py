"""Infranor SMT-BD1 servo amplifier emulator (serial side) and a pseudo-terminal server.

:class:`SMTBD1Emulator` takes exactly the bytes the real amplifier gets and answers as the
thesis's driver expects (section 3.1, appendices A and B), in virtual time at 9600 bit/s
8N1; :class:`PtyServer` serves it on a pseudo terminal in real time for pyserial. What
each command does here, replies and timing: docs/nodes.md.
"""

from __future__ import annotations

import bisect
import contextlib
import math
import os
import re
import select
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass
from enum import StrEnum
from typing import TYPE_CHECKING, NamedTuple

from eha_amplifier.protocol import (
    BAUD_RATE,
    MAX_RPM,
    PROMPT,
    RPM_PER_VOLT,
    TERMINATOR,
    XOFF,
    XON,
    byte_time,
    speed_word_to_rpm,
)

if TYPE_CHECKING:
    from collections.abc import Callable
    from types import TracebackType

REJECT_REPLY = b'?\r\n' + PROMPT
"""Reply to an unknown or malformed command."""

GARBLED_REPLY = b'\xfe#\x8d\r\n'
"""What a garbled amplifier sends instead of each reply: no prompt, no ``?``."""

MAX_LINE = 32
"""Longest command accepted, in characters."""

ACCEPTED_WITHOUT_EFFECT = frozenset(
    'AD ID ME NP PM CL AF FC BP KP KI FI KE KV IN IM TL VL RC ZN ZP ZW VE HW ER SS'.split()
)
"""Mnemonics of appendix B this emulator accepts without modelling them."""

_LF = 0x0A
_CR = TERMINATOR[0]
_XON = XON[0]
_XOFF = XOFF[0]
_SHORTEST_COMMAND = 3
"""Bytes of the shortest command that changes the drive state (``MA``, ``AR`` and CR)."""
_CONTROL_BYTES = frozenset((_LF, _CR, _XON, _XOFF))
"""Bytes that are not part of a command line (LF is ignored)."""
_SYNTAX = re.compile(rb'([A-Z]{2})([0-9A-Z]*)')
_CV_COMMAND = re.compile(rb'CV[0-9A-F]{4}')


class AmplifierMode(StrEnum):
    """Speed reference the amplifier follows."""

    DISCONNECTED = 'disconnected'
    """No reference (power-up and after ``MS0``)."""

    MANUAL = 'manual'
    """Digital reference: serial ``CV`` speed words (``manual.txt``)."""

    AUTOMATIC = 'automatic'
    """Analog +-10 V speed input (``automatic.txt``)."""


_MANUAL = AmplifierMode.MANUAL
_AUTOMATIC = AmplifierMode.AUTOMATIC
"""Module names for the members: an enum class attribute costs 70 ns a lookup."""


@dataclass(frozen=True)
class SMTBD1Config:
    """Timing of the emulator."""

    baudrate: float = BAUD_RATE
    """Line rate in bit/s, both directions."""

    processing_time: float = 1.0e-3
    """Seconds from a command's CR to its effect and the start of its reply."""

    def __post_init__(self) -> None:
        if not self.baudrate > 0:
            raise ValueError(f'baudrate must be positive, got {self.baudrate!r}')
        if self.processing_time < 0:
            raise ValueError(f'processing_time must be >= 0, got {self.processing_time!r}')


class CommandRecord(NamedTuple):
    """A command line as the emulator received it (a named tuple: one per frame)."""

    time: float
    """When its CR had fully arrived, in seconds."""
    text: str
    """The line without CR and LF (non-ASCII bytes escaped)."""
    accepted: bool


class _Drive(NamedTuple):
    time: float
    mode: AmplifierMode
    enabled: bool
    speed_word: int


def _drive_time(drive: _Drive) -> float:
    return drive.time


def _analog_time(entry: tuple[float, float]) -> float:
    return entry[0]


class SMTBD1Emulator:
    """SMT-BD1 serial side in virtual time (seconds, non-decreasing across calls).

    :meth:`receive` takes bytes the host writes at a time, :meth:`pending_output`
    returns what the amplifier has fully sent by a time, :meth:`speed_rpm` the speed
    demand in effect. Setting :attr:`silent` makes it a hung amplifier: bytes are
    recorded in :attr:`received` and otherwise ignored. Setting :attr:`garbled` makes it
    a broken line: commands act as before, each reply is ``GARBLED_REPLY``.
    """

    def __init__(self, config: SMTBD1Config | None = None) -> None:
        self.config = config or SMTBD1Config()
        self.byte_time = byte_time(self.config.baudrate)
        self.silent = False
        self.garbled = False
        self.received = bytearray()
        self.commands: list[CommandRecord] = []
        self.overruns = 0
        """Commands that began arriving while a reply was still being sent."""
        self._line = bytearray()
        self._selecting = False
        self._selected: AmplifierMode | None = None
        self._drive = [_Drive(float('-inf'), AmplifierMode.DISCONNECTED, False, 0)]
        self._analog = [(float('-inf'), 0.0)]
        self._digital_speed: tuple[_Drive | None, float] = (None, 0.0)
        """The last drive state that was in effect with no analog input, and its speed."""
        self._rx_free_at = float('-inf')
        self._tx_free_at = float('-inf')
        self._reply_done_at = float('-inf')
        self._scheduled: deque[tuple[float, int]] = deque()
        self._held = bytearray()
        self._paused = False
        self._now = float('-inf')

    @property
    def mode(self) -> AmplifierMode:
        """Mode after all received commands."""
        return self._drive[-1].mode

    @property
    def enabled(self) -> bool:
        """True when the drive runs (after ``MA``, until ``AR`` or ``MS0``)."""
        return self._drive[-1].enabled

    @property
    def speed_word(self) -> int:
        """Digital speed word after all received commands."""
        return self._drive[-1].speed_word

    @property
    def paused(self) -> bool:
        """True while XOFF holds the transmitter."""
        return self._paused

    def receive(self, data: bytes, t: float) -> None:
        """Take bytes the host wrote at time ``t``; they arrive at 10 bits a byte."""
        self._advance(t)
        self.received += data
        arrival = max(t, self._rx_free_at)
        step = self.byte_time
        if self.silent:
            for _ in data:
                arrival += step
            self._rx_free_at = arrival
            return
        line = self._line
        for byte in data:
            arrival += step
            if byte in _CONTROL_BYTES:
                self._rx_free_at = arrival
                self._on_control_byte(byte, arrival)
                continue
            if not line and (arrival < self._reply_done_at or self._held):
                self.overruns += 1
            if len(line) <= MAX_LINE:
                line.append(byte)
        self._rx_free_at = arrival

    def inject_output(self, data: bytes, t: float) -> None:
        """Send raw bytes from time ``t`` on (line noise, a test's garbage)."""
        self._advance(t)
        self._transmit(data, t)

    def set_analog_input(self, volts: float, t: float) -> None:
        """Set the analog speed input (volts) from time ``t`` on."""
        self._advance(t)
        if math.isnan(volts):
            raise ValueError('volts must be a number, got NaN')
        self._analog.append((t, float(volts)))

    def pending_output(self, t: float) -> bytes:
        """Return the bytes fully sent by time ``t`` and not returned before."""
        self._advance(t)
        out = bytearray()
        while self._scheduled and self._scheduled[0][0] <= t:
            out.append(self._scheduled.popleft()[1])
        return bytes(out)

    def next_output_time(self) -> float | None:
        """Time the next byte will have been sent, or None when nothing is due."""
        return self._scheduled[0][0] if self._scheduled else None

    def speed_rpm(self, t: float) -> float:
        """Return the motor speed demand in effect at time ``t`` in rpm."""
        self._advance(t)
        drives = self._drive
        if len(drives) > 1 and drives[1].time <= t:
            del drives[:bisect.bisect_right(drives, t, key=_drive_time) - 1]
        drive = drives[0]
        cached, rpm = self._digital_speed
        if drive is cached:
            return rpm  # the drive state is the one of the last call (the 1 kHz path)
        if not drive.enabled:
            rpm = 0.0
        elif drive.mode is _MANUAL:
            rpm = speed_word_to_rpm(drive.speed_word)
        else:
            analog_index = bisect.bisect_right(self._analog, t, key=_analog_time) - 1
            volts = self._analog[analog_index][1]
            del self._analog[:analog_index]
            return min(max(volts * RPM_PER_VOLT, -MAX_RPM), MAX_RPM)
        self._digital_speed = (drive, rpm)
        return rpm

    def speed_fixed_until(self, t: float) -> float:
        """Return a time before which :meth:`speed_rpm` keeps the value it returned last.

        That holds if nothing is written before ``t``. The time is the next change of the
        drive state already received, or the earliest a command written from ``t`` on can
        act: its bytes (the shortest, two letters and CR, or a CR that ends the line begun)
        at 10 bits a byte, then the processing time. With the analog input in effect it is
        ``t``: the input may change then.
        """
        drives = self._drive
        for drive in drives:
            if drive.enabled and drive.mode is _AUTOMATIC:
                return t
        arrival = max(t, self._rx_free_at)
        for _ in range(1 if self._line else _SHORTEST_COMMAND):
            arrival += self.byte_time  # as receive() sums it
        ready = arrival + self.config.processing_time
        return min(drives[1].time, ready) if len(drives) > 1 else ready

    def _advance(self, t: float) -> None:
        if t < self._now:
            raise ValueError(f'time must not decrease: got {t!r} after {self._now!r}')
        self._now = t

    def _on_control_byte(self, byte: int, arrival: float) -> None:
        if byte == _XOFF:
            self._pause(arrival)
        elif byte == _XON:
            self._resume(arrival)
        elif byte == _CR:
            self._execute(bytes(self._line), arrival)
            self._line.clear()

    def _execute(self, line: bytes, t: float) -> None:
        ready = t + self.config.processing_time
        if not line:
            self._reply(PROMPT, ready)
            return
        accepted = len(line) <= MAX_LINE and self._apply(line, ready)
        text = line.decode('ascii', 'backslashreplace')
        self.commands.append(CommandRecord(t, text, accepted))
        self._reply(PROMPT if accepted else REJECT_REPLY, ready)

    def _apply(self, line: bytes, t: float) -> bool:
        drive = self._drive[-1]
        if line.startswith(b'CV'):  # speed words, 90 a second: one pattern for the line
            if not _CV_COMMAND.fullmatch(line):
                return False
            if drive.enabled and drive.mode is _MANUAL:
                self._set_drive(t, drive.mode, True, int(line[2:], 16))
            return True
        match = _SYNTAX.fullmatch(line)
        if match is None:
            return False
        mnemonic, argument = match.group(1).decode(), match.group(2)
        if mnemonic == 'MS':
            if not argument.isdigit() and argument:
                return False
            if not argument:
                self._selecting = True
            elif argument == b'0':
                self._selecting = False
                self._selected = None
                self._set_drive(t, AmplifierMode.DISCONNECTED, False, 0)
        elif mnemonic in ('DI', 'AN'):
            if argument:
                return False
            if self._selecting:
                self._selected = (
                    AmplifierMode.MANUAL if mnemonic == 'DI' else AmplifierMode.AUTOMATIC
                )
        elif mnemonic == 'MA':
            if argument:
                return False
            self._selecting = False
            if self._selected is not None:
                self._set_drive(t, self._selected, True, 0)
        elif mnemonic == 'AR':
            if argument:
                return False
            self._set_drive(t, drive.mode, False, 0)
        elif mnemonic not in ACCEPTED_WITHOUT_EFFECT:
            return False
        return True

    def _set_drive(self, t: float, mode: AmplifierMode, enabled: bool, word: int) -> None:
        self._drive.append(_Drive(t, mode, enabled, word))

    def _reply(self, data: bytes, ready: float) -> None:
        self._transmit(GARBLED_REPLY if self.garbled else data, ready)
        self._reply_done_at = self._tx_free_at

    def _transmit(self, data: bytes, ready: float) -> None:
        if self._paused:
            self._held.extend(data)
            return
        for byte in data:
            start = max(ready, self._tx_free_at)
            self._tx_free_at = start + self.byte_time
            self._scheduled.append((self._tx_free_at, byte))

    def _pause(self, t: float) -> None:
        self._paused = True
        held = bytearray()
        while self._scheduled and self._scheduled[-1][0] - self.byte_time >= t:
            held.insert(0, self._scheduled.pop()[1])
        self._held[:0] = held
        self._tx_free_at = self._scheduled[-1][0] if self._scheduled else min(self._tx_free_at, t)

    def _resume(self, t: float) -> None:
        if not self._paused:
            return
        self._paused = False
        held = bytes(self._held)
        self._held.clear()
        self._transmit(held, t)
        if held:
            self._reply_done_at = max(self._reply_done_at, self._tx_free_at)


class PtyServer:
    """Serve an emulator on a pseudo terminal in real time.

    The slave side (:attr:`path`) is in raw mode and stays open in this server, so
    clients may open and close it; :meth:`close` closes both sides, which a
    client sees as a disconnected port. The emulator is used under :attr:`lock`.
    """

    def __init__(
        self,
        emulator: SMTBD1Emulator,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.emulator = emulator
        self.lock = threading.Lock()
        self._clock = clock
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self._wake_r, self._wake_w = os.pipe()
        self._closed = False
        self._thread = threading.Thread(target=self._serve, name='smtbd1-pty', daemon=True)
        self._thread.start()

    def inject_output(self, data: bytes) -> None:
        """Send raw bytes to the client now (line noise, garbage)."""
        with self.lock:
            self.emulator.inject_output(data, self._clock())
        os.write(self._wake_w, b'x')

    def set_analog_input(self, volts: float) -> None:
        """Set the emulator's analog speed input from now on."""
        with self.lock:
            self.emulator.set_analog_input(volts, self._clock())

    def speed_rpm(self) -> float:
        """Return the speed demand in effect now, in rpm."""
        with self.lock:
            return self.emulator.speed_rpm(self._clock())

    def close(self) -> None:
        """Stop serving and close the pseudo terminal."""
        if self._closed:
            return
        self._closed = True
        os.write(self._wake_w, b'x')
        self._thread.join()
        for fd in (self._master, self._slave, self._wake_r, self._wake_w):
            os.close(fd)

    def __enter__(self) -> PtyServer:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    def _serve(self) -> None:
        while not self._closed:
            with self.lock:
                due = self.emulator.next_output_time()
            timeout = None if due is None else max(0.0, due - self._clock())
            readable, _, _ = select.select([self._master, self._wake_r], [], [], timeout)
            if self._wake_r in readable:
                os.read(self._wake_r, 64)
            data = b''
            if self._master in readable:
                with contextlib.suppress(BlockingIOError):
                    data = os.read(self._master, 1024)
            with self.lock:
                now = self._clock()
                if data:
                    self.emulator.receive(data, now)
                out = self.emulator.pending_output(now)
            if out:
                # A line without a listener loses what is sent, as a real one does.
                with contextlib.suppress(BlockingIOError):
                    os.write(self._master, out)
