"""Gurley ISC3N encoder card: register protocol, port I/O and register emulator.

The port of the thesis's Simulink S-function ``isc3n.c``/``isc3n.h`` (appendix A) to
Python: the driver, ``/dev/port`` access and an emulator of the card's registers. The
register map and what the thesis leaves open: docs/nodes.md.
"""

from __future__ import annotations

import errno
import math
import os
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING, Protocol

from eha_common.actuator import MAX_ACTUATOR_SPEED as MAX_ACTUATOR_SPEED  # re-exported
from eha_common.actuator import MAX_PLAUSIBLE_SPEED, SCALE_RESOLUTION

if TYPE_CHECKING:
    from collections.abc import Callable
    from types import TracebackType

COUNTER_BITS = 32
COUNTER_MODULUS = 1 << COUNTER_BITS
COUNTER_MASK = COUNTER_MODULUS - 1
WORD_MASK = 0xFFFF

CHANNELS = 3
REGISTER_SPAN = 6
"""Number of consecutive I/O ports the driver addresses (``base+0`` to ``base+5``)."""

MIN_BASE_ADDRESS = 0x100
"""Lowest accepted base; ports below 0x100 belong to the PC's system devices."""

MAX_BASE_ADDRESS = 0xFFFF - (REGISTER_SPAN - 1)
"""Highest base whose six registers fit into the x86 16-bit I/O port space."""

DATA_LOW = 0x00
DATA_HIGH = 0x01
SELECT = 0x02
MODE_A = 0x03
MODE_B = 0x04
LATCH_RESET = 0x05

MSW_SELECT = (0x59, 0x5B, 0x5D)
"""``Port1`` of ``diSelectChannel``: select the most significant word, per channel."""

LSW_SELECT = (0x58, 0x5A, 0x5C)
"""``Port2`` of ``diSelectChannel``: select the least significant word, per channel."""

DEFAULT_METRES_PER_COUNT = SCALE_RESOLUTION
"""Resolution of the upgraded linear scale (thesis section 3.2)."""

class ISC3NError(Exception):
    """Base of all errors of this module."""


class PortAccessError(ISC3NError):
    """The I/O port device cannot be opened."""


class ISC3NProtocolError(ISC3NError):
    """The emulator received an access the card would not make sense of."""


class ISC3NStartError(ISC3NError):
    """Initialising the card (``start``) failed on a port access."""


class ISC3NReadError(ISC3NError):
    """The counter could not be read; no position is available for this sample."""


class ISC3NMode(IntEnum):
    """Mode of operation, the ``MODE`` parameter of the S-function."""

    CONTINUOUS_COUNT = 0
    REFERENCE_INITIALISATION = 1

    @property
    def registers(self) -> tuple[int, int]:
        """Bytes ``diSetMode`` writes to ``base+3`` and ``base+4``."""
        return _MODE_REGISTERS[self]


_MODE_REGISTERS = {
    ISC3NMode.CONTINUOUS_COUNT: (0x00, 0x00),
    ISC3NMode.REFERENCE_INITIALISATION: (0x10, 0x2A),
}


def to_signed32(value: int) -> int:
    """Interpret the low 32 bits of value as a two's complement integer."""
    value &= COUNTER_MASK
    return value - COUNTER_MODULUS if value & (1 << (COUNTER_BITS - 1)) else value


def _check_byte(name: str, value: int) -> None:
    if not 0 <= value <= 0xFF:
        msg = f'{name} must be a byte (0..255), got {value!r}'
        raise ValueError(msg)


class PortIO(Protocol):
    """Byte access to the x86 I/O port space."""

    def read_byte(self, address: int) -> int:
        """Read one byte (``inb``) from I/O port address."""
        ...

    def write_byte(self, address: int, value: int) -> None:
        """Write one byte (``outb``) to I/O port address."""
        ...


class DevPortIO:
    """Port I/O through Linux ``/dev/port``.

    Each access is one ``pread``/``pwrite`` of one byte at file offset equal to
    the port address; the kernel turns it into ``inb``/``outb``. Opening the
    device needs ``CAP_SYS_RAWIO`` (in practice: root) and a kernel built with
    ``CONFIG_DEVPORT``.
    """

    def __init__(self, path: str = '/dev/port') -> None:
        """Open path for reading and writing.

        Raises:
            PortAccessError: The device is missing or access is denied.

        """
        self.path = path
        try:
            self._fd: int | None = os.open(path, os.O_RDWR | os.O_CLOEXEC)
        except FileNotFoundError as exc:
            msg = (
                f'I/O port device {path} does not exist: the kernel lacks CONFIG_DEVPORT, or a '
                'container was started without "--device /dev/port"; use backend:=sim without '
                'the card'
            )
            raise PortAccessError(msg) from exc
        except PermissionError as exc:
            msg = (
                f'permission denied opening {path}: raw port access needs root or '
                'CAP_SYS_RAWIO (run with sudo, or "sudo setcap cap_sys_rawio+ep" on the '
                'python executable; in a container add "--cap-add SYS_RAWIO")'
            )
            raise PortAccessError(msg) from exc
        except OSError as exc:
            msg = f'cannot open I/O port device {path}: {exc.strerror}'
            raise PortAccessError(msg) from exc

    def _fileno(self) -> int:
        if self._fd is None:
            msg = f'{self.path} is closed'
            raise ValueError(msg)
        return self._fd

    @staticmethod
    def _check_address(address: int) -> None:
        if not 0 <= address <= 0xFFFF:
            msg = f'address must be an I/O port (0x0000..0xFFFF), got {address!r}'
            raise ValueError(msg)

    def read_byte(self, address: int) -> int:
        """Read one byte from port address.

        Raises:
            OSError: The read failed or returned no data.

        """
        self._check_address(address)
        data = os.pread(self._fileno(), 1, address)
        if len(data) != 1:
            raise OSError(errno.EIO, f'no data from {self.path} at port 0x{address:04X}')
        return data[0]

    def write_byte(self, address: int, value: int) -> None:
        """Write one byte to port address.

        Raises:
            OSError: The write failed or wrote nothing.

        """
        self._check_address(address)
        _check_byte('value', value)
        if os.pwrite(self._fileno(), bytes((value,)), address) != 1:
            raise OSError(errno.EIO, f'nothing written to {self.path} at port 0x{address:04X}')

    def close(self) -> None:
        """Close the device; further accesses raise ValueError."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> DevPortIO:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc_val: BaseException | None,
        exc_tb: TracebackType | None,
    ) -> None:
        self.close()


class ISC3NEmulator:
    """Register-level emulator of the ISC3N card with three 32-bit counters.

    Behaviour where the thesis is silent (assumptions of this emulator):

    - Writing a select code to ``base+2`` latches the selected 16-bit word of
      the selected channel at that instant; ``base+0``/``base+1`` then read the
      low/high byte of the latched word, in any order and repeatedly. A count
      change between selecting the MSW and the LSW therefore tears the 32-bit
      value by 65536 counts, but the two bytes of one word never tear.
    - Preset: after a select, the high byte written to ``base+1`` is held and
      the following low-byte write to ``base+0`` loads the 16-bit word into the
      selected half of the counter (the driver writes high then low). A low
      byte without a preceding high byte since the select is rejected.
    - The mode registers are card-wide (``diSetMode`` writes them before any
      select); the driver's two byte pairs are the only accepted values and
      counting is identical in both modes, since the thesis does not say what
      reference initialisation changes.
    - ``base+5`` is a write strobe; every write resets the trigger latch and is
      counted in ``latch_resets``.
    - Reading ``base+2`` or ``base+5``, any access outside ``base+0`` to
      ``base+5``, an unknown select code, or a data access with no word
      selected raises ISC3NProtocolError.
    - Power-up: counters 0, mode registers 0x00, no word selected.
    """

    def __init__(
        self,
        base_address: int = 0x300,
        on_access: Callable[[int, int | None], None] | None = None,
    ) -> None:
        """Create a card at base_address.

        Args:
            base_address: I/O base address of the card.
            on_access: Called with (address, value) before each write and with
                (address, None) before each read is served; a simulator or a
                test moves the counts from here, or raises OSError to fail
                the access.

        """
        _check_base_address(base_address)
        self.base_address = base_address
        self.on_access = on_access
        self.mode_registers = [0x00, 0x00]
        self.latch_resets = 0
        self._counts = [0] * CHANNELS
        self._selected: tuple[int, bool] | None = None
        self._latched_word = 0
        self._pending_high: int | None = None

    def count(self, channel: int) -> int:
        """Return the raw unsigned 32-bit count of channel."""
        _check_channel(channel)
        return self._counts[channel]

    def set_count(self, channel: int, counts: int) -> None:
        """Set the counter of channel to counts modulo 2^32 (encoder motion)."""
        _check_channel(channel)
        self._counts[channel] = counts & COUNTER_MASK

    def advance(self, channel: int, delta_counts: int) -> None:
        """Move the counter of channel by delta_counts, wrapping modulo 2^32."""
        _check_channel(channel)
        self._counts[channel] = (self._counts[channel] + delta_counts) & COUNTER_MASK

    @property
    def mode(self) -> ISC3NMode:
        """Mode set by the mode registers.

        Raises:
            ISC3NProtocolError: The two registers hold halves of different modes.

        """
        for mode, registers in _MODE_REGISTERS.items():
            if tuple(self.mode_registers) == registers:
                return mode
        msg = 'mode registers hold 0x{:02X}/0x{:02X}, which is no mode'.format(
            *self.mode_registers,
        )
        raise ISC3NProtocolError(msg)

    def _offset(self, address: int) -> int:
        offset = address - self.base_address
        if not 0 <= offset < REGISTER_SPAN:
            msg = (
                f'port 0x{address:04X} is outside the card '
                f'(0x{self.base_address:04X}..0x{self.base_address + REGISTER_SPAN - 1:04X})'
            )
            raise ISC3NProtocolError(msg)
        return offset

    def _require_selection(self, what: str) -> tuple[int, bool]:
        if self._selected is None:
            msg = f'{what} with no word selected: write a select code to base+2 first'
            raise ISC3NProtocolError(msg)
        return self._selected

    def read_byte(self, address: int) -> int:
        """Serve a read of port address."""
        offset = self._offset(address)
        if self.on_access is not None:
            self.on_access(address, None)
        if offset in (DATA_LOW, DATA_HIGH):
            self._require_selection('data read')
            return (self._latched_word >> (8 * offset)) & 0xFF
        if offset in (MODE_A, MODE_B):
            return self.mode_registers[offset - MODE_A]
        msg = f'base+{offset} is write-only as far as the thesis documents it'
        raise ISC3NProtocolError(msg)

    def write_byte(self, address: int, value: int) -> None:
        """Serve a write of value to port address."""
        offset = self._offset(address)
        _check_byte('value', value)
        if self.on_access is not None:
            self.on_access(address, value)
        if offset == SELECT:
            self._select(value)
        elif offset == DATA_HIGH:
            self._require_selection('preset high byte')
            self._pending_high = value
        elif offset == DATA_LOW:
            self._load_word(value)
        elif offset in (MODE_A, MODE_B):
            allowed = {registers[offset - MODE_A] for registers in _MODE_REGISTERS.values()}
            if value not in allowed:
                msg = (
                    f'0x{value:02X} is no value of mode register base+{offset} '
                    f'(driver writes {", ".join(f"0x{v:02X}" for v in sorted(allowed))})'
                )
                raise ISC3NProtocolError(msg)
            self.mode_registers[offset - MODE_A] = value
        else:
            self.latch_resets += 1

    def _select(self, code: int) -> None:
        if code in MSW_SELECT:
            channel, msw = MSW_SELECT.index(code), True
        elif code in LSW_SELECT:
            channel, msw = LSW_SELECT.index(code), False
        else:
            msg = f'0x{code:02X} is no select code (0x58..0x5D)'
            raise ISC3NProtocolError(msg)
        self._selected = (channel, msw)
        self._latched_word = (self._counts[channel] >> (16 if msw else 0)) & WORD_MASK
        self._pending_high = None

    def _load_word(self, low: int) -> None:
        channel, msw = self._require_selection('preset low byte')
        if self._pending_high is None:
            msg = 'preset low byte before the high byte: the driver writes base+1 then base+0'
            raise ISC3NProtocolError(msg)
        word = self._pending_high << 8 | low
        self._pending_high = None
        shift = 16 if msw else 0
        keep = self._counts[channel] & ~(WORD_MASK << shift) & COUNTER_MASK
        self._counts[channel] = keep | word << shift


def _check_channel(channel: int) -> None:
    if not isinstance(channel, int) or channel not in range(CHANNELS):
        msg = f'channel must be 0, 1 or 2 (card connector), got {channel!r}'
        raise ValueError(msg)


def _check_base_address(base_address: int) -> None:
    if not isinstance(base_address, int) or not (
        MIN_BASE_ADDRESS <= base_address <= MAX_BASE_ADDRESS
    ):
        msg = (
            f'base_address must lie in 0x{MIN_BASE_ADDRESS:04X}..0x{MAX_BASE_ADDRESS:04X} '
            f'(six ports above the PC system devices), got {base_address!r}'
        )
        raise ValueError(msg)


@dataclass(frozen=True)
class ISC3NParameters:
    """Parameters of the encoder driver, the S-function's parameters in SI units.

    The S-function outputs ``diGetValue / CONV_FACTOR`` and presets the counter
    to ``PRESET = PRESET_RAW * CONV_FACTOR``; ``CONV_FACTOR`` is counts per
    output unit (1e6 for the earlier 1 um scale with output in metres, which
    the appendix's "raw output of encoder is microns" describes) and
    ``PRESET_RAW`` is the preset in output units. Here
    ``metres_per_count = 1 / CONV_FACTOR`` (50 nm, ``CONV_FACTOR = 2e7`` per
    metre, for the upgraded scale) and ``preset_counts = PRESET_RAW *
    CONV_FACTOR``, given in counts so no float rounding enters the preset (the
    S-function computes it in single precision, exact only below 2^24 counts).

    Attributes:
        base_address: I/O base address of the card (``BASE_ADDRESS``).
        channel: Connector 0, 1 or 2 the encoder is attached to (``CHANNEL``).
        mode: Mode of operation (``MODE``).
        preset_counts: Counter value loaded by ``start``, a C ``int`` as in
            ``diResetCounter``.
        metres_per_count: Scale resolution in metres.

    """

    base_address: int = 0x300
    channel: int = 0
    mode: ISC3NMode = ISC3NMode.CONTINUOUS_COUNT
    preset_counts: int = 0
    metres_per_count: float = DEFAULT_METRES_PER_COUNT

    def __post_init__(self) -> None:
        """Validate all parameters."""
        _check_base_address(self.base_address)
        _check_channel(self.channel)
        try:
            object.__setattr__(self, 'mode', ISC3NMode(self.mode))
        except ValueError:
            msg = (
                'mode must be 0 (continuous count) or 1 (reference initialisation), '
                f'got {self.mode!r}'
            )
            raise ValueError(msg) from None
        preset = self.preset_counts
        if not isinstance(preset, int) or not -(1 << 31) <= preset < 1 << 31:
            msg = f'preset_counts must fit a signed 32-bit int, got {self.preset_counts!r}'
            raise ValueError(msg)
        if not (math.isfinite(self.metres_per_count) and self.metres_per_count > 0):
            msg = f'metres_per_count must be positive and finite, got {self.metres_per_count!r}'
            raise ValueError(msg)


class ISC3NDriver:
    """Driver of one ISC3N channel, the port of the thesis's S-function.

    ``start`` performs ``mdlStart``; ``read_counts`` performs ``diGetValue``
    (guarded against torn reads); ``read_position`` performs ``mdlOutputs``
    and unwraps the 32-bit counter.
    """

    def __init__(
        self,
        io: PortIO,
        base_address: int = 0x300,
        channel: int = 0,
        mode: ISC3NMode = ISC3NMode.CONTINUOUS_COUNT,
        preset_counts: int = 0,
        metres_per_count: float = DEFAULT_METRES_PER_COUNT,
        max_read_attempts: int = 3,
    ) -> None:
        """Create a driver; see ISC3NParameters for the parameters.

        Args:
            io: Port access, DevPortIO or ISC3NEmulator.
            base_address: I/O base address of the card.
            channel: Connector 0, 1 or 2.
            mode: Mode of operation.
            preset_counts: Counter value loaded by start.
            metres_per_count: Scale resolution in metres.
            max_read_attempts: LSW reads allowed before an unstable MSW
                makes read_counts fail.

        """
        self.parameters = ISC3NParameters(
            base_address, channel, mode, preset_counts, metres_per_count
        )
        if max_read_attempts < 1:
            msg = f'max_read_attempts must be at least 1, got {max_read_attempts!r}'
            raise ValueError(msg)
        self.io = io
        self.max_read_attempts = max_read_attempts
        self._started = False
        self._previous_raw: int | None = None
        self._position_counts = 0

    def start(self) -> None:
        """Initialise the card as ``mdlStart`` does.

        Writes the mode registers (``diSetMode``), resets the trigger latch
        (``diResetLatch``) and loads the preset (``diResetCounter``: select MSW,
        bits 31-24 to ``base+1``, bits 23-16 to ``base+0``; select LSW, bits
        15-8 to ``base+1``, bits 7-0 to ``base+0``). ``diSelectChannel`` only
        chooses the select codes and touches no port. Clears the position
        history.

        Raises:
            ISC3NStartError: A port access failed.

        """
        par = self.parameters
        base = par.base_address
        preset = par.preset_counts & COUNTER_MASK
        mode_a, mode_b = par.mode.registers
        writes = (
            (base + MODE_A, mode_a),
            (base + MODE_B, mode_b),
            (base + LATCH_RESET, 0x00),
            (base + SELECT, MSW_SELECT[par.channel]),
            (base + DATA_HIGH, preset >> 24 & 0xFF),
            (base + DATA_LOW, preset >> 16 & 0xFF),
            (base + SELECT, LSW_SELECT[par.channel]),
            (base + DATA_HIGH, preset >> 8 & 0xFF),
            (base + DATA_LOW, preset & 0xFF),
        )
        self._started = False
        try:
            for address, value in writes:
                self.io.write_byte(address, value)
        except OSError as exc:
            msg = f'initialising ISC3N at 0x{base:04X} failed: {exc}'
            raise ISC3NStartError(msg) from exc
        self._started = True
        self._previous_raw = None
        self._position_counts = 0

    def _read_word(self, select: int) -> int:
        base = self.parameters.base_address
        self.io.write_byte(base + SELECT, select)
        low = self.io.read_byte(base + DATA_LOW)
        high = self.io.read_byte(base + DATA_HIGH)
        return high << 8 | low

    def read_counts(self) -> int:
        """Read the raw unsigned 32-bit count.

        Each word is read as the driver does (select, low byte, high byte).
        The MSW and LSW are latched at different instants; a carry between
        them would be off by 65536 counts. So the MSW is read before and after
        the LSW, and the LSW is read again while the two MSW readings differ.
        A count that crosses a 65536 boundary and returns within one read is
        not detected; is_implausible_jump flags the resulting jump.

        Raises:
            ISC3NReadError: A port access failed, read was called before
                start, or the MSW changed on every attempt.

        """
        if not self._started:
            msg = 'ISC3N read before start(): the card is not initialised'
            raise ISC3NReadError(msg)
        channel = self.parameters.channel
        try:
            msw = self._read_word(MSW_SELECT[channel])
            for _ in range(self.max_read_attempts):
                lsw = self._read_word(LSW_SELECT[channel])
                msw_after = self._read_word(MSW_SELECT[channel])
                if msw_after == msw:
                    return msw << 16 | lsw
                msw = msw_after
        except OSError as exc:
            msg = f'reading ISC3N channel {channel} failed: {exc}'
            raise ISC3NReadError(msg) from exc
        msg = (
            f'ISC3N channel {channel}: MSW changed during each of '
            f'{self.max_read_attempts} reads'
        )
        raise ISC3NReadError(msg)

    def read_position_counts(self) -> int:
        """Read the signed, unwrapped position in counts.

        The first read after start has no history and is the two's complement
        value of the 32-bit count (what the S-function's ``int32`` arithmetic
        yields). Every later read adds the signed 32-bit difference to the
        previous raw count, so the position stays continuous across the 2^31
        and 2^32 boundaries, provided the counter moves less than 2^31 counts
        (107 m) between reads.

        Raises:
            ISC3NReadError: The count could not be read.

        """
        return self.unwrap_counts(self.read_counts())

    def unwrap_counts(self, raw: int) -> int:
        """Return the signed, unwrapped position in counts for a raw 32-bit count.

        The arithmetic half of :meth:`read_position_counts`, for a count that was read
        already (the batch simulator hands the plant's counter straight to it).
        """
        previous = self._previous_raw
        if raw == previous:
            return self._position_counts  # no count since the last read (most 1 kHz reads)
        if previous is None:
            self._position_counts = to_signed32(raw)
        else:
            self._position_counts += to_signed32(raw - previous)
        self._previous_raw = raw
        return self._position_counts

    def read_position(self) -> float:
        """Read the position in metres (``mdlOutputs``), see read_position_counts.

        Raises:
            ISC3NReadError: The count could not be read.

        """
        return self.read_position_counts() * self.parameters.metres_per_count


def is_implausible_jump(
    previous_position: float,
    position: float,
    sample_period: float,
    max_speed: float = MAX_PLAUSIBLE_SPEED,
    metres_per_count: float = DEFAULT_METRES_PER_COUNT,
) -> bool:
    """Tell whether the load cannot have moved from previous_position to position.

    The limit is max_speed times sample_period plus one count of
    quantisation; the default speed is ``eha_common.actuator.MAX_PLAUSIBLE_SPEED``,
    twice the rod speed at full pump flow (4000 rpm, ``D_p / A``), about 0.28 m/s.

    Args:
        previous_position: Position of the previous sample in metres.
        position: Position of this sample in metres.
        sample_period: Time between the two samples in seconds.
        max_speed: Fastest plausible load speed in m/s.
        metres_per_count: Scale resolution in metres.

    """
    for name, value in (
        ('sample_period', sample_period),
        ('max_speed', max_speed),
        ('metres_per_count', metres_per_count),
    ):
        if not (math.isfinite(value) and value > 0):
            msg = f'{name} must be positive and finite, got {value!r}'
            raise ValueError(msg)
    return abs(position - previous_position) > max_speed * sample_period + metres_per_count
