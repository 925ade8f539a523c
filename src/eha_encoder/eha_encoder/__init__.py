"""Gurley ISC3N optical encoder card for the EHA: driver, port I/O, emulator, sampling policy."""

from .isc3n import (
    DevPortIO,
    ISC3NDriver,
    ISC3NEmulator,
    ISC3NError,
    ISC3NMode,
    ISC3NParameters,
    ISC3NProtocolError,
    ISC3NReadError,
    ISC3NStartError,
    PortAccessError,
    PortIO,
    is_implausible_jump,
)
from .sampler import EncoderSampler, Level, Sample, SampleCounters

__all__ = [
    'DevPortIO',
    'EncoderSampler',
    'ISC3NDriver',
    'ISC3NEmulator',
    'ISC3NError',
    'ISC3NMode',
    'ISC3NParameters',
    'ISC3NProtocolError',
    'ISC3NReadError',
    'ISC3NStartError',
    'Level',
    'PortAccessError',
    'PortIO',
    'Sample',
    'SampleCounters',
    'is_implausible_jump',
]
