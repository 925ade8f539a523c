"""Infranor SMT-BD1 serial protocol: speed words, ``CV`` frames and command files.

A port of the speed encoding of the thesis's S-function ``serial_cstm`` (appendix A,
``SendComm`` and the clamp in ``mdlOutputs``) and the command files of appendix B; wire
settings 9600 bit/s 8N1, XON/XOFF (section 3.1). docs/amplifier.md derives the encoding
and notes appendix B's ``neg100rpm.txt`` discrepancy.
"""

from __future__ import annotations

import math
import re
import struct
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Iterable

VOLTS_LIMIT = 10.0
"""Demand clamp of ``mdlOutputs``, in volts (the amplifier's analog input range)."""

RPM_PER_VOLT = 400.0
"""Motor speed per volt of demand (``SendComm``: ``In_Volts*400``)."""

MAX_RPM = 4000.0
"""Motor speed at full-scale speed word (Mavilor MA-30 maximum, ``/4000``)."""

FULL_SCALE_WORD = 32767
"""Speed word at :data:`MAX_RPM` (``*32767``)."""

WORD_MASK = 0xFFFF

BAUD_RATE = 9600
"""Line rate in bit/s (section 3.1)."""

BITS_PER_BYTE = 10
"""Bits on the wire per byte at 8N1: start bit, 8 data bits, stop bit."""

PROMPT = b':'
"""Byte the amplifier sends when it is ready for the next command."""

TERMINATOR = b'\r'
"""End of a command (``SendComm`` writes byte 13)."""

XON = b'\x11'
XOFF = b'\x13'

SPEED_COMMAND = 'CV'

COMMAND_FILES = (
    'initiate',
    'manual',
    'stop',
    'automatic',
    'disconnect',
    '10rpm',
    '100rpm',
    'neg100rpm',
    '0rpm',
)
"""Names of the appendix B command files (without ``.txt``)."""

SERIAL_SPEED_CONTROL = ('initiate', 'manual')
"""Files that prepare the amplifier for serial speed commands (section 3.1)."""

ANALOG_SPEED_CONTROL = ('initiate', 'automatic')
"""Files that prepare the amplifier for its analog speed input (section 3.1)."""

STOP_SEQUENCE = ('stop',)
"""Files that stop the motor in either mode."""

SHUTDOWN_SEQUENCE = ('disconnect',)
"""Files that prepare the amplifier for shutdown."""

_COMMAND_PATTERN = re.compile(r'[A-Z]{2}[0-9A-Z]*')


class NegativeEncoding(StrEnum):
    """How a negative demand becomes a 16-bit speed word."""

    ONES_COMPLEMENT = 'ones_complement'
    """``~round(|value|) & 0xffff``, as ``SendComm`` does."""

    TWOS_COMPLEMENT = 'twos_complement'
    """``-round(|value|) & 0xffff``, the exact negative."""


_ONES_COMPLEMENT = NegativeEncoding.ONES_COMPLEMENT
"""A module name for the member: an enum class attribute costs 70 ns a lookup."""
_FLOAT32 = struct.Struct('f')
_SPEED_FRAME = SPEED_COMMAND.encode('ascii') + b'%04X' + TERMINATOR
_pack_float32 = _FLOAT32.pack
_unpack_float32 = _FLOAT32.unpack


def byte_time(baudrate: float = BAUD_RATE) -> float:
    """Return the wire time of one 8N1 byte in seconds."""
    if not baudrate > 0:
        raise ValueError(f'baudrate must be positive, got {baudrate!r}')
    return BITS_PER_BYTE / baudrate


def clamp_volts(volts: float) -> float:
    """Limit a demand to +-:data:`VOLTS_LIMIT` as ``mdlOutputs`` does."""
    if math.isnan(volts):
        raise ValueError('volts must be a number, got NaN')
    return min(max(volts, -VOLTS_LIMIT), VOLTS_LIMIT)


def parse_negative_encoding(value: NegativeEncoding | str) -> NegativeEncoding:
    """Return the :class:`NegativeEncoding` named ``value``, else raise ValueError naming it."""
    if isinstance(value, NegativeEncoding):
        return value
    try:
        return NegativeEncoding(value)
    except ValueError:
        names = [member.value for member in NegativeEncoding]
        raise ValueError(f'negative_encoding must be one of {names}, got {value!r}') from None


def volts_to_speed_word(
    volts: float,
    negative_encoding: NegativeEncoding | str = NegativeEncoding.ONES_COMPLEMENT,
) -> int:
    """Return the 16-bit speed word ``SendComm`` sends for a demand in volts.

    The demand is clamped to +-10 V; the scaled value is rounded to a C ``float``
    (single precision) before rounding half up on its magnitude, as in the driver.
    """
    encoding = parse_negative_encoding(negative_encoding)
    if not -VOLTS_LIMIT <= volts <= VOLTS_LIMIT:  # outside the range, or NaN
        volts = clamp_volts(volts)
    # C float (single precision) rounding of the scaled value, as the driver's float_val.
    float_val = _unpack_float32(
        _pack_float32(volts * RPM_PER_VOLT * FULL_SCALE_WORD / MAX_RPM))[0]
    if float_val >= 0:
        return int(float_val + 0.5)
    magnitude = int(-float_val + 0.5)
    if encoding is _ONES_COMPLEMENT:
        return ~magnitude & WORD_MASK
    return -magnitude & WORD_MASK


class SpeedWordEncoder:
    """Turns volts demands into the speed words of the ``CV`` frames, one encoding.

    The one path from a demand to its word, for the amplifier node and the batch simulator.
    The last demand's word is kept: at 1 kHz the demand mostly repeats.
    """

    __slots__ = ('_volts', '_word', 'negative_encoding')

    def __init__(
        self, negative_encoding: NegativeEncoding | str = NegativeEncoding.ONES_COMPLEMENT,
    ) -> None:
        """Encode negative demands by ``negative_encoding``; ValueError names a bad one."""
        self.negative_encoding = parse_negative_encoding(negative_encoding)
        self._volts = 0.0
        self._word = 0

    def word(self, volts: float) -> int:
        """Return the speed word of a demand [V] (see :func:`volts_to_speed_word`)."""
        if volts != self._volts:
            self._word = volts_to_speed_word(volts, self.negative_encoding)
            self._volts = volts
        return self._word


def rpm_to_speed_word(
    rpm: float,
    negative_encoding: NegativeEncoding = NegativeEncoding.ONES_COMPLEMENT,
) -> int:
    """Return the speed word for a motor speed in rpm (via volts, 400 rpm/V)."""
    return volts_to_speed_word(rpm / RPM_PER_VOLT, negative_encoding)


def check_speed_word(word: int) -> int:
    """Return ``word`` if it is a 16-bit speed word, else raise ``ValueError``."""
    if word.__class__ is int and 0 <= word <= WORD_MASK:
        return word  # the common case, without the isinstance checks (1 kHz path)
    if not isinstance(word, int) or isinstance(word, bool) or not 0 <= word <= WORD_MASK:
        raise ValueError(f'speed word must be an int in 0..0xFFFF, got {word!r}')
    return word


def speed_word_to_rpm(word: int) -> float:
    """Return the motor speed in rpm the amplifier runs at for a speed word.

    Assumes the amplifier reads the word as signed 16-bit two's complement scaled
    by 4000/32767 rpm per count.
    """
    signed = check_speed_word(word)
    if signed & 0x8000:
        signed -= 0x10000
    return signed * MAX_RPM / FULL_SCALE_WORD


def speed_frame(word: int) -> bytes:
    """Return the ``CV`` frame for a speed word: ``b'CV'``, four upper-case hex digits, CR."""
    return _SPEED_FRAME % check_speed_word(word)


def command_frame(command: str) -> bytes:
    """Return the bytes that send one command (its ASCII text and a CR)."""
    if not _COMMAND_PATTERN.fullmatch(command):
        raise ValueError(
            f'command must be two upper-case letters and optional upper-case letters or '
            f'digits, got {command!r}'
        )
    return command.encode('ascii') + TERMINATOR


def _default_directories() -> tuple[Path, ...]:
    here = Path(__file__).resolve().parent
    source = here.parent / 'config'
    # Installed ament_python layout: <prefix>/lib/pythonX.Y/site-packages/eha_amplifier
    # with the data files in <prefix>/share/eha_amplifier/config.
    if len(here.parents) < 4:
        return (source,)
    installed = here.parents[3] / 'share' / 'eha_amplifier' / 'config'
    return (source, installed)


def command_file_path(name: str, directory: Path | None = None) -> Path:
    """Return the path of a command file (``name`` as in :data:`COMMAND_FILES`).

    Without ``directory`` the source tree's ``config/`` and the installed
    ``share/eha_amplifier/config`` are searched.
    """
    if name not in COMMAND_FILES:
        raise ValueError(f'command file name must be one of {COMMAND_FILES}, got {name!r}')
    candidates = (Path(directory),) if directory is not None else _default_directories()
    for candidate in candidates:
        path = candidate / f'{name}.txt'
        if path.is_file():
            return path
    searched = ', '.join(str(candidate) for candidate in candidates)
    raise FileNotFoundError(f'command file {name}.txt not found in {searched}')


def read_command_file(name: str, directory: Path | None = None) -> tuple[str, ...]:
    """Return the commands of a command file in sending order (one per line)."""
    text = command_file_path(name, directory).read_text(encoding='ascii')
    commands = tuple(line.strip() for line in text.splitlines() if line.strip())
    for command in commands:
        command_frame(command)
    return commands


def command_frames(name: str, directory: Path | None = None) -> list[bytes]:
    """Return the byte frames of a command file in sending order."""
    return [command_frame(command) for command in read_command_file(name, directory)]


def sequence_frames(names: Iterable[str], directory: Path | None = None) -> list[bytes]:
    """Return the frames of several command files, concatenated in order."""
    return [frame for name in names for frame in command_frames(name, directory)]
