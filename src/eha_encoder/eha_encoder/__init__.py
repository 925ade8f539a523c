"""Gurley ISC3N optical encoder card for the EHA: driver, port I/O and emulator."""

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

__all__ = [
    'DevPortIO',
    'ISC3NDriver',
    'ISC3NEmulator',
    'ISC3NError',
    'ISC3NMode',
    'ISC3NParameters',
    'ISC3NProtocolError',
    'ISC3NReadError',
    'ISC3NStartError',
    'PortAccessError',
    'PortIO',
    'is_implausible_jump',
]
