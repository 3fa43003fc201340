"""Open a serial port for one program only, so a second `gope` cannot talk to a robot that is running.

A second opener is refused twice over: the kernel's exclusive-tty flag (TIOCEXCL) makes open() fail with EBUSY
for other unprivileged processes before they can touch the line, and an advisory lock (flock, as pyserial's
`exclusive=True`) is taken before the line is configured, which every program of ours, root included, honours.
"""

from __future__ import annotations

import fcntl
import termios

import serial

from agent.kernel.interfaces import DeviceError


def open_exclusive(port: str, baud: int, *, timeout_s: float | None, write_timeout_s: float | None = None,
                   device: str) -> serial.Serial:
    """A configured pyserial port held exclusively; DeviceError naming `device` and the cause otherwise."""
    try:
        link = serial.Serial(port, baud, timeout=timeout_s, write_timeout=write_timeout_s, exclusive=True)
    except serial.SerialException as exc:
        if "exclusively lock" in str(exc) or getattr(exc, "errno", None) == 16:  # flock refused, or EBUSY
            raise DeviceError(f"{device}: the port {port} is in use by another process (a running `gope`?); "
                              "stop it first") from None
        raise DeviceError(f"{device}: cannot open the serial port {port} at {baud} baud ({exc}); is the USB "
                          "cable plugged in, and may this user open it (dialout group)? `gope hw probe` lists "
                          "the ports") from None
    except (OSError, ValueError) as exc:
        raise DeviceError(f"{device}: cannot open the serial port {port} at {baud} baud ({exc})") from None
    try:
        fcntl.ioctl(link.fileno(), termios.TIOCEXCL)
    except OSError:
        pass  # not a tty that supports it (the flock still holds)
    return link
