"""The runtime's one port to the sensors: a pull-style measurement source.

The runtime asks for measurements only when it needs an observation (and, until every
stream has delivered once, to know whether it can start one). It hands the source its
stream buffers, and the source appends to each every measurement of that stream received
by ``now`` that it has not appended before, in capture order:

- the simulated cell (:class:`latsim.sim.sensors.SimulatedSensors`) delivers each sample
  after its stream's observation latency, and reads the F/T sensor's samples from the
  plant in one batch per observation (a batch read is several times cheaper per sample
  than one read per 60 Hz sample, and the sensor's output does not depend on how it is
  read), and films camera frames as :class:`~latsim.sensing.LazyFrame` objects rendered
  only if an observation uses them;
- a real-time runner drains the queues its sensor threads fill.

Pull rather than push: pushing every measurement as it happens would make the simulated
cell read the F/T sensor and deliver every pose and frame at every instant, most of which
no observation ever uses. Measurements are stamped with their capture time (receive time
minus the stream's calibrated latency) and their receive time.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

from latsim.sensing import StreamBuffer


class MeasurementSource(Protocol):
    """Where the runtime's measurements come from."""

    def receive(self, now: float, buffers: Mapping[str, StreamBuffer]) -> None:
        """Append to ``buffers[name]`` every measurement of stream *name* received by *now*
        and not appended before, oldest first, for each stream named in *buffers*.

        :param now: the current time (s), never earlier than at the previous call.
        :param buffers: the streams wanted, by stream name; a vector stream gets
            ``(t_capture, t_receive, value)`` samples, a frame stream
            :class:`~latsim.sensing.Measurement` or :class:`~latsim.sensing.LazyFrame`.
        """
        ...


__all__ = ["MeasurementSource"]
