"""Camera faults for tests: wraps any camera and, after a number of reads, blacks out, freezes or raises.

Stands in for hardware misbehaving (a covered lens, a cable pulled, the user pressing Ctrl-C mid-read); the camera
behind it and everything downstream run unchanged.
"""

from __future__ import annotations

import numpy as np

from agent.kernel.interfaces import Camera, DeviceContext, Frame, Intrinsics


class FaultyCamera(DeviceContext):
    def __init__(self, camera: Camera) -> None:
        self._camera = camera
        self.reads = 0
        self._blackout_after: int | None = None
        self._blackout_until: int | None = None
        self._raise_after: int | None = None
        self._exception: BaseException | None = None
        self._freeze_after: int | None = None
        self._frozen: Frame | None = None

    def blackout_after(self, reads: int, until: int | None = None) -> None:
        """Frames from read number `reads` (0-based) on, up to `until` (exclusive, None: for ever), are black, with
        no depth: nothing can be seen."""
        self._blackout_after, self._blackout_until = reads, until

    def freeze_after(self, reads: int) -> None:
        """From read number `reads` on, every read returns the frame of the read before (new stamp): a stalled
        stream, as a USB camera whose driver keeps handing out its last buffer."""
        self._freeze_after = reads

    def raise_after(self, reads: int, exception: BaseException) -> None:
        """Read number `reads` (0-based) raises `exception`."""
        self._raise_after, self._exception = reads, exception

    @property
    def intrinsics(self) -> Intrinsics:
        return self._camera.intrinsics

    def connect(self) -> None:
        self._camera.connect()

    def close(self) -> None:
        self._camera.close()

    def read(self) -> Frame:
        index, self.reads = self.reads, self.reads + 1
        if self._raise_after is not None and index >= self._raise_after:
            raise self._exception
        frame = self._camera.read()
        if self._freeze_after is not None and index >= self._freeze_after and self._frozen is not None:
            return Frame(self._frozen.color, self._frozen.intrinsics, frame.stamp_s, self._frozen.depth_m,
                         self._frozen.normals)
        self._frozen = frame
        if self._blackout_after is not None and index >= self._blackout_after and (
                self._blackout_until is None or index < self._blackout_until):
            depth = None if frame.depth_m is None else np.full_like(frame.depth_m, np.inf)
            return Frame(np.zeros_like(frame.color), frame.intrinsics, frame.stamp_s, depth, None if
                         frame.normals is None else np.zeros_like(frame.normals))
        return frame
